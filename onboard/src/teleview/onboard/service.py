"""``teleview onboard``: cameras and gimbal of one vehicle, published on Zenoh (design §2).

The wiring: the cameras' streams into the frame publisher (:mod:`teleview.onboard.frame_publisher`:
pacing, link adaptation, keyframe requests), gimbal and body attitude out, the autopilot's pose out
(:mod:`teleview.onboard.autopilot`), gimbal commands through the
command gate (:mod:`teleview.onboard.command_gate`: limits, watchdog), the clock queryable
(:func:`teleview.common.clock.answer_clock_query`), a liveliness token and health once a second.
"""

from __future__ import annotations

import concurrent.futures
import functools
import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import zenoh
from numpy.typing import NDArray

from teleview.common import keys, messages
from teleview.common.clock import answer_clock_query
from teleview.common.command_auth import verifier_for
from teleview.common.devices import SimCamera
from teleview.common.geometry import IDENTITY_QUAT, Quat
from teleview.common.rig import RigConfig
from teleview.common.service import ServiceBase
from teleview.common.session import ATTITUDE, FRAMES, publisher
from teleview.onboard.autopilot.base import PoseReading, RangeReading
from teleview.onboard.autopilot.factory import make_autopilot
from teleview.onboard.camera.factory import make_camera
from teleview.onboard.camera.stream import CameraStream
from teleview.onboard.command_gate import CommandGate
from teleview.onboard.frame_publisher import FramePublisher
from teleview.onboard.gimbal.base import AttitudeReading
from teleview.onboard.gimbal.factory import make_gimbal

if TYPE_CHECKING:
    from teleview.onboard.camera.sim import SimSources
    from teleview.sim.world import World

F64 = NDArray[np.float64]
log = logging.getLogger("teleview.onboard")
#: How long a stop waits for the simulated world still being made (a cold cache's build is not waited for).
WORLD_WAIT_S = 2.0


class OnboardService(ServiceBase):
    def __init__(
        self,
        rig: RigConfig,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
    ) -> None:
        super().__init__("onboard", rig.vehicle, connect=connect, listen=listen, zenoh_config=zenoh_config)
        self.rig = rig
        self.config = rig.onboard
        self.vehicle = rig.vehicle
        self.streams: dict[str, CameraStream] = {}
        self._world: concurrent.futures.Future[World] | None = None  # the simulated world, being made
        self.gimbal = make_gimbal(self.config.gimbal)
        autopilot = self.config.autopilot
        self.autopilot = None if autopilot is None else make_autopilot(autopilot)
        self.poses_published = 0
        self.rejected: Counter[str] = Counter()
        verifier = verifier_for(
            self.config.command_senders,
            self.config.command_ca,
            zenoh_config,
            field="onboard",
            boot_id=self.boot_id,
            window_s=self.config.command_window_s,
        )
        self.gate = CommandGate(rig, self.gimbal, self.rejected, verifier)
        self.frames: FramePublisher | None = None
        self._seq: Counter[str] = Counter()
        self._seq_lock = threading.Lock()
        self.attitude_published = 0
        self._attitude_times: deque[float] = deque(maxlen=2048)

    def _next_seq(self, key: str) -> int:
        with self._seq_lock:
            self._seq[key] += 1
            return self._seq[key]

    def start(self) -> None:
        session = self.open()
        v = self.vehicle
        frames: dict[tuple[str, str], zenoh.Publisher] = {
            (name, cfg.encoding): publisher(session, keys.camera(v, name, cfg.encoding), FRAMES)
            for name, cfg in (("ptz", self.config.ptz), ("omni", self.config.omni))
        }
        self.frames = FramePublisher(
            self.config, frames, self.streams, stop=self.stopping, rejected=self.rejected
        )
        self._pub = {
            "attitude": publisher(session, keys.gimbal_attitude(v), ATTITUDE),
            "body": publisher(session, keys.body_attitude(v), ATTITUDE),
            "pose": publisher(session, keys.body_pose(v), ATTITUDE),
        }
        self.declare(
            session.declare_queryable(
                keys.clock(v),
                functools.partial(answer_clock_query, rejected=self.rejected, boot_id=self.boot_id),
            ),
            session.declare_subscriber(keys.gimbal_cmd(v), self.gate.on_command),
            session.declare_subscriber(keys.link_feedback(v), self.frames.on_feedback),
            *(
                session.declare_subscriber(
                    keys.keyframe_request(v, name), functools.partial(self.frames.on_keyframe, name)
                )
                for name in ("ptz", "omni")
            ),
        )
        self.gimbal.on_attitude(self._publish_attitude)
        self.gimbal.on_body(self._publish_body)
        self.gimbal.connect()
        if self.autopilot is not None:
            self.autopilot.on_pose(self._publish_pose)
            self.autopilot.connect()
        # Up before the cameras start: their devices open on their own threads (a missing one is retried,
        # never a failed start), and the first frame then always follows "up".
        self.announce_up()
        self._start_cameras()
        self.spawn(functools.partial(self.gate.watchdog_loop, self.stopping), "watchdog")
        self.spawn(
            functools.partial(self.health_loop, self.config.health_period_s, self._publish_health), "health"
        )

    def _world_builder(self) -> Callable[[], World]:
        """The simulated scene: the built-in one, with a study's task or a calibration board in it if the
        config has one."""
        from teleview.sim.world import default_world  # noqa: PLC0415 - only sim cameras need it

        if self.config.sim_task is not None:
            from teleview.sim.scenes import task_world  # noqa: PLC0415

            task = self.config.sim_task
            return functools.partial(task_world, task.task, distance_m=task.distance_m)
        spec = self.config.sim_board
        if spec is None:
            return functools.partial(default_world, plane_distance_m=self.config.sim_plane_m)
        from teleview.common.board import Board  # noqa: PLC0415
        from teleview.sim.scenes import board_world  # noqa: PLC0415

        board = Board.parse(spec.board)
        return functools.partial(
            board_world, board, distance_m=spec.distance_m, yaw_deg=spec.yaw_deg, pitch_deg=spec.pitch_deg
        )

    def _start_cameras(self) -> None:
        assert self.frames is not None
        sources: SimSources | None = None
        if any(isinstance(c, SimCamera) for c in (self.config.ptz, self.config.omni)):
            from teleview.onboard.camera.sim import SimSources  # noqa: PLC0415 - only sim cameras need it
            from teleview.sim.world import world_in_background  # noqa: PLC0415

            self._world = world_in_background(self._world_builder())
            sources = SimSources(
                world=self._world,  # the service is up at once; the cameras wait for the world
                rig=self.rig,
                gimbal=self._gimbal_q,
                zoom_mm=lambda: self.gate.zoom_mm,
                body=self._body_q,
                centre=self._centre,
            )
        for name, cfg in (("ptz", self.config.ptz), ("omni", self.config.omni)):
            stream = CameraStream(
                name,
                functools.partial(make_camera, name, cfg, sources=sources),
                cfg,
                self.frames.publish,
                delay_s=cfg.delay_s if isinstance(cfg, SimCamera) else 0.0,
                nice=self.config.video_nice,
            )
            stream.adapter = self.frames.link
            stream.start()
            self.streams[name] = stream

    def _gimbal_q(self) -> Quat:
        q = self.gimbal.pointing()
        return IDENTITY_QUAT if q is None else q

    def _body_q(self) -> Quat:
        reading = self.gimbal.latest_body()
        return IDENTITY_QUAT if reading is None else reading.q

    def _centre(self) -> F64:
        """Where the vehicle is (world, m): the autopilot's position, or the origin without one."""
        centre = None if self.autopilot is None else self.autopilot.centre()
        return np.zeros(3) if centre is None else centre

    def _publish_pose(self, pose: PoseReading, newest_range: RangeReading | None) -> None:
        """The autopilot's pose on ``body/pose``, as it said it (the ground refuses what no vehicle does)."""

        def three(v: F64) -> tuple[float, float, float]:
            return (float(v[0]), float(v[1]), float(v[2]))

        q = pose.q
        message = messages.BodyPose(
            seq=self._next_seq("pose"),
            capture_ns=pose.capture_ns,
            position=three(pose.position),
            velocity=three(pose.velocity),
            q=None if q is None else (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            covariance=None if pose.covariance is None else three(pose.covariance),
            source=pose.source,
            range_m=None if newest_range is None else newest_range.distance_m,
            range_ns=None if newest_range is None else newest_range.capture_ns,
        )
        self._pub["pose"].put(messages.encode(message))
        self.poses_published += 1

    def _attitude_message(self, key: str, reading: AttitudeReading) -> bytes:
        q = reading.q
        rate = reading.rate
        return messages.encode(
            messages.AttitudeSample(
                seq=self._next_seq(key),
                capture_ns=reading.capture_ns,
                q=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                rate=(float(rate[0]), float(rate[1]), float(rate[2])),
                frame="vehicle" if reading.frame == "vehicle" else "earth",
                flags=reading.flags,
            )
        )

    def _publish_attitude(self, reading: AttitudeReading) -> None:
        self._pub["attitude"].put(self._attitude_message("attitude", reading))
        self.attitude_published += 1
        self._attitude_times.append(time.monotonic())

    def attitude_hz(self) -> float:
        """Attitude samples published per second over the last two seconds."""
        now = time.monotonic()
        recent = [t for t in list(self._attitude_times) if now - t <= 2.0]
        return 0.0 if len(recent) < 2 else (len(recent) - 1) / max(recent[-1] - recent[0], 1e-9)

    def _publish_body(self, reading: AttitudeReading) -> None:
        self._pub["body"].put(self._attitude_message("body", reading))

    def health(self) -> messages.Health:
        return messages.Health(
            seq=self._next_seq("health"),
            service="onboard",
            stamp_ns=time.time_ns(),
            boot_id=self.boot_id,
            cameras={name: stream.stats() for name, stream in self.streams.items()},
            gimbal={
                **self.gimbal.link(),
                "attitude_published": self.attitude_published,
                "attitude_hz": round(self.attitude_hz(), 1),
                **(
                    {}
                    if self.autopilot is None
                    else {f"autopilot_{k}": v for k, v in self.autopilot.link().items()}
                ),
                "poses_published": self.poses_published,
            },
            commands=self.gate.counters(),
            peers=self.peers.health() if self.peers is not None else {},
        )

    def _publish_health(self, _tick: int) -> None:
        self.publish_health(messages.encode(self.health()))

    def close(self) -> None:
        self.request_stop()
        for stream in self.streams.values():
            stream.request_stop()  # all cameras at once: each may be in the middle of a frame
        self.gimbal.close()
        if self.autopilot is not None:
            self.autopilot.close()
        for stream in self.streams.values():
            stream.join()
        if self._world is not None and not self._world.done():
            # The world's thread runs OpenCV; a process that exits under it aborts ("terminate called
            # without an active exception"). Read from the cache it is done in a fraction of a second.
            concurrent.futures.wait([self._world], timeout=WORLD_WAIT_S)
        self.close_base(join_s=2.0)
