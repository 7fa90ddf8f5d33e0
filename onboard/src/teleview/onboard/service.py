"""``teleview onboard``: cameras and gimbal of one vehicle, published on Zenoh (design §2).

Publishes PTZ and omni JPEG frames (header in the attachment), gimbal and body attitude; answers the
clock queryable; follows gimbal commands within limits, with a watchdog that stops the gimbal when
commands stop; declares a liveliness token and publishes health once a second.
"""

from __future__ import annotations

import concurrent.futures
import functools
import logging
import math
import threading
import time
import zlib
from collections import Counter, deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import zenoh

from teleview.common import chunks, keys, messages
from teleview.common.devices import OnboardConfig, SimCamera
from teleview.common.geometry import IDENTITY_QUAT, Quat
from teleview.common.rig import RigConfig
from teleview.common.service import ServiceBase
from teleview.common.session import ATTITUDE, FRAMES, publisher
from teleview.onboard.camera.base import make_camera
from teleview.onboard.camera.frames import EncodedFrame
from teleview.onboard.camera.stream import CameraStream
from teleview.onboard.gimbal.base import AttitudeReading, make_gimbal
from teleview.onboard.link_adapt import Configured, LinkAdapter

if TYPE_CHECKING:
    from teleview.onboard.camera.sim import SimSources
    from teleview.sim.world import World

log = logging.getLogger("teleview.onboard")
WATCHDOG_PERIOD_S = 0.01
#: On a constrained link a frame's pieces go out over this share of its frame interval.
PACING_SHARE = 0.5
MAX_PIECE_SPACING_S = 0.02
#: How long a stop waits for the simulated world still being made (a cold cache's build is not waited for).
WORLD_WAIT_S = 2.0


class CommandRejected(ValueError):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def check_command(cmd: messages.GimbalCommand, config: OnboardConfig, rig: RigConfig) -> None:
    """Raise :class:`CommandRejected` if ``cmd`` is outside the configured limits."""
    lim = config.limits
    if not (math.isfinite(cmd.yaw) and math.isfinite(cmd.pitch)):
        raise CommandRejected("not_finite", f"yaw {cmd.yaw}, pitch {cmd.pitch}")
    if cmd.mode == "rate":
        if abs(cmd.yaw) > lim.yaw_rate_deg_s or abs(cmd.pitch) > lim.pitch_rate_deg_s:
            raise CommandRejected(
                "out_of_range",
                f"rates yaw {cmd.yaw}, pitch {cmd.pitch} deg/s beyond "
                f"{lim.yaw_rate_deg_s}/{lim.pitch_rate_deg_s}",
            )
    elif not (
        lim.pitch_min_deg <= cmd.pitch <= lim.pitch_max_deg and lim.yaw_min_deg <= cmd.yaw <= lim.yaw_max_deg
    ):
        raise CommandRejected(
            "out_of_range", f"angles yaw {cmd.yaw}, pitch {cmd.pitch} deg outside the limits"
        )
    if cmd.zoom_mm is not None and not (rig.ptz.focal_min_mm <= cmd.zoom_mm <= rig.ptz.focal_max_mm):
        raise CommandRejected(
            "out_of_range", f"zoom {cmd.zoom_mm} mm outside {rig.ptz.focal_min_mm}-{rig.ptz.focal_max_mm}"
        )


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
        self.link: LinkAdapter | None = None  # fits the video to the ground's reports (config adapt_to_link)
        self.gimbal = make_gimbal(self.config.gimbal)
        self.zoom_mm = self.config.zoom_mm
        self._seq: Counter[str] = Counter()
        self._seq_lock = threading.Lock()
        self.attitude_published = 0
        self._attitude_times: deque[float] = deque(maxlen=2048)
        self.commands: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._last_command = 0.0
        self._moving = False
        self._cmd_lock = threading.Lock()
        self.watchdog_stops = 0

    def _next_seq(self, key: str) -> int:
        with self._seq_lock:
            self._seq[key] += 1
            return self._seq[key]

    def start(self) -> None:
        session = self.open()
        v = self.vehicle
        self._pub = {
            (name, cfg.encoding): publisher(session, keys.camera(v, name, cfg.encoding), FRAMES)
            for name, cfg in (("ptz", self.config.ptz), ("omni", self.config.omni))
        } | {
            "attitude": publisher(session, keys.gimbal_attitude(v), ATTITUDE),
            "body": publisher(session, keys.body_attitude(v), ATTITUDE),
        }
        self.declare(
            session.declare_queryable(keys.clock(v), self._on_clock),
            session.declare_subscriber(keys.gimbal_cmd(v), self._on_command),
            session.declare_subscriber(keys.link_feedback(v), self._on_feedback),
            *(
                session.declare_subscriber(
                    keys.keyframe_request(v, name), functools.partial(self._on_keyframe, name)
                )
                for name in ("ptz", "omni")
            ),
        )
        self.gimbal.on_attitude(self._publish_attitude)
        self.gimbal.on_body(self._publish_body)
        self.gimbal.connect()
        self._start_cameras()
        self.spawn(self._watchdog_loop, "watchdog")
        self.spawn(
            functools.partial(self.health_loop, self.config.health_period_s, self._publish_health), "health"
        )
        self.announce_up()

    def _start_cameras(self) -> None:
        if self.config.adapt_to_link:
            self.link = LinkAdapter(
                {
                    name: Configured(
                        cfg.jpeg_quality,
                        cfg.scale,
                        getattr(cfg, "fps", 30.0),
                        0 if cfg.encoding == "jpeg" else round(cfg.bitrate_mbps * 1e6),
                    )
                    for name, cfg in (("ptz", self.config.ptz), ("omni", self.config.omni))
                }
            )
        sources: SimSources | None = None
        if any(isinstance(c, SimCamera) for c in (self.config.ptz, self.config.omni)):
            from teleview.onboard.camera.sim import SimSources  # noqa: PLC0415 - only sim cameras need it
            from teleview.sim.world import world_in_background  # noqa: PLC0415

            self._world = world_in_background()
            sources = SimSources(
                world=self._world,  # the service is up at once; the cameras wait for the world
                rig=self.rig,
                gimbal=self._gimbal_q,
                zoom_mm=lambda: self.zoom_mm,
                body=self._body_q,
            )
        for name, cfg in (("ptz", self.config.ptz), ("omni", self.config.omni)):
            stream = CameraStream(
                name,
                functools.partial(make_camera, name, cfg, sources=sources),
                cfg,
                self._publish_frame,
                delay_s=cfg.delay_s if isinstance(cfg, SimCamera) else 0.0,
                nice=self.config.video_nice,
            )
            stream.adapter = self.link
            stream.start()
            self.streams[name] = stream

    def _zoom(self) -> float:
        return self.zoom_mm

    def _gimbal_q(self) -> Quat:
        q = self.gimbal.pointing()
        return IDENTITY_QUAT if q is None else q

    def _body_q(self) -> Quat:
        reading = self.gimbal.latest_body()
        return IDENTITY_QUAT if reading is None else reading.q

    def _publish_frame(self, frame: EncodedFrame) -> None:
        header = messages.FrameHeader(
            seq=frame.seq,
            camera=frame.camera,
            capture_ns=frame.capture_ns,
            publish_ns=time.time_ns(),
            width=frame.width,
            height=frame.height,
            codec=frame.codec,
            keyframe=frame.keyframe,
            crc32=None if frame.repeat else zlib.crc32(frame.data),
            repeat=frame.repeat,
            sim_q=frame.sim_q,
            focal_mm=frame.focal_mm,
            drops=frame.drops,
        )
        pub = self._pub[(frame.camera, frame.codec)]
        link = self.link
        constrained = frame.codec != "jpeg" or (link is not None and link.level > 0)
        if link is None or not link.engaged or not constrained or len(frame.data) <= chunks.CHUNK_BYTES:
            pub.put(frame.data, attachment=messages.encode(header))
            return
        # A constrained link (or a large access unit, a keyframe): the frame in pieces, spread over part of
        # its interval, so that attitude and commands pass between them rather than queue behind a whole
        # frame (teleview.common.chunks).
        pieces = chunks.split(header, frame.data)
        camera_fps = getattr(getattr(self.config, frame.camera), "fps", 30.0)
        spacing = PACING_SHARE / min(link.applied(frame.camera).max_fps, camera_fps) / len(pieces)
        for i, (piece_header, piece) in enumerate(pieces):
            if i and self._stop.wait(min(spacing, MAX_PIECE_SPACING_S)):  # the pacing rate; ends on stop
                return
            pub.put(piece, attachment=messages.encode(piece_header))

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

    def _on_clock(self, query: zenoh.Query) -> None:
        received = time.time_ns()
        sent = 0
        payload = query.payload
        if payload is not None:
            try:
                sent = messages.decode(payload.to_bytes(), messages.ClockRequest).sent_ns
            except messages.MessageError as exc:
                self.rejected[f"clock_{exc.reason}"] += 1
        reply = messages.ClockReply(request_sent_ns=sent, received_ns=received, replied_ns=time.time_ns())
        query.reply(query.key_expr, messages.encode(reply))

    def _on_command(self, sample: zenoh.Sample) -> None:
        try:
            cmd = messages.decode(sample.payload.to_bytes(), messages.GimbalCommand)
            check_command(cmd, self.config, self.rig)
        except (messages.MessageError, CommandRejected) as exc:
            self.rejected[exc.reason] += 1
            log.debug("gimbal command rejected: %s", exc)
            return
        with self._cmd_lock:
            self._last_command = time.monotonic()
            if cmd.mode == "rate":
                self.gimbal.set_rates(cmd.yaw, cmd.pitch)
                self._moving = cmd.yaw != 0.0 or cmd.pitch != 0.0
            else:
                self.gimbal.set_angles(cmd.yaw, cmd.pitch)
                self._moving = False
            if cmd.zoom_mm is not None:
                self.zoom_mm = cmd.zoom_mm
        self.commands[cmd.mode] += 1

    def _on_keyframe(self, camera: str, sample: zenoh.Sample) -> None:
        """The ground asks for a keyframe; the stream honours it unless it made one just now (counted)."""
        try:
            request = messages.decode(sample.payload.to_bytes(), messages.KeyframeRequest)
        except messages.MessageError as exc:
            self.rejected[f"keyframe_{exc.reason}"] += 1
            return
        stream = self.streams.get(camera)
        if stream is not None and stream.request_keyframe():
            log.debug("camera %s: keyframe requested (%s)", camera, request.reason)

    def _on_feedback(self, sample: zenoh.Sample) -> None:
        try:
            report = messages.decode(sample.payload.to_bytes(), messages.LinkFeedback)
        except messages.MessageError as exc:
            self.rejected[f"feedback_{exc.reason}"] += 1
            return
        if self.link is None:
            return
        before = self.link.level
        bitrate = self.link.bitrate
        target_before = 0.0 if bitrate is None else bitrate.target_bps
        level = self.link.update(report)
        if bitrate is not None and abs(bitrate.target_bps - target_before) > 0.1 * max(target_before, 1.0):
            split = self.link.applied("ptz").bitrate_bps, self.link.applied("omni").bitrate_bps
            log.info(
                "video bitrate %.2f -> %.2f Mbit/s (ptz %.2f, omni %.2f; queueing %.0f ms)",
                target_before / 1e6,
                bitrate.target_bps / 1e6,
                split[0] / 1e6,
                split[1] / 1e6,
                self.link.queue_s * 1000,
            )
        if level != before:
            ptz = self.link.applied("ptz")
            log.info(
                "link level %d -> %d (ptz: quality %d, scale %.2f, at most %g fps; queueing %.0f ms)",
                before,
                level,
                ptz.quality,
                ptz.scale,
                ptz.max_fps,
                self.link.queue_s * 1000,
            )

    def _watchdog_loop(self) -> None:
        timeout = self.config.command_timeout_s
        while not self._stop.wait(WATCHDOG_PERIOD_S):  # a periodic check, not a synchronisation
            with self._cmd_lock:
                if self._moving and time.monotonic() - self._last_command > timeout:
                    self.gimbal.set_rates(0.0, 0.0)
                    self._moving = False
                    self.watchdog_stops += 1
                    log.info(
                        "command watchdog: no command for %.0f ms, gimbal rates set to zero", timeout * 1000
                    )

    def health(self) -> messages.Health:
        return messages.Health(
            seq=self._next_seq("health"),
            service="onboard",
            stamp_ns=time.time_ns(),
            cameras={name: stream.stats() for name, stream in self.streams.items()},
            gimbal={
                **self.gimbal.link(),
                "attitude_published": self.attitude_published,
                "attitude_hz": round(self.attitude_hz(), 1),
            },
            commands={
                **{f"accepted_{k}": v for k, v in self.commands.items()},
                **{f"rejected_{k}": v for k, v in self.rejected.items()},
                "watchdog_stops": self.watchdog_stops,
                "zoom_mm": self.zoom_mm,
            },
            peers=self.peers.health() if self.peers is not None else {},
        )

    def _publish_health(self, _tick: int) -> None:
        self.publish_health(messages.encode(self.health()))

    def close(self) -> None:
        self.request_stop()
        for stream in self.streams.values():
            stream.request_stop()  # all cameras at once: each may be in the middle of a frame
        self.gimbal.close()
        for stream in self.streams.values():
            stream.join()
        if self._world is not None and not self._world.done():
            # The world's thread runs OpenCV; a process that exits under it aborts ("terminate called
            # without an active exception"). Read from the cache it is done in a fraction of a second.
            concurrent.futures.wait([self._world], timeout=WORLD_WAIT_S)
        self.close_base(join_s=2.0)
