"""``teleview servo``: the servo loop as a Zenoh service.

Its vision is either the stereo pairs on ``teleview/{c}/stereo/jpeg``, measured here by the image front end
(:mod:`vision`; each pose it finds is also published on ``teleview/{c}/servo/pose``), or poses another
service measured, on ``teleview/{c}/servo/pose`` (the TCP pose vision measured, t_d late). It runs one
controller per axis at the control rate on its own thread, drives the arm, publishes
``teleview/{c}/servo/state`` at 10 Hz, and obeys ``stop``/``start`` on ``teleview/{c}/servo/cmd``. Every stop
(command, vision watchdog, workspace, protective stop) is logged with its reason and published in the state.

It starts stopped: nothing moves until a start command (signed, where senders are configured), however
many poses come, and a restarted service waits for a new one (``servo.start_running``: a simulated cell that
starts on vision's first pose, as the demo's). A pose older than ``servo.max_pose_age``, or stamped at or
before the last, stops the arm; a goal outside the workspace box is refused.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections import Counter
from collections.abc import Sequence

import cv2
import numpy as np
import zenoh

from teleview.cell.camera.base import StereoCameraError, split
from teleview.cell.loop import LoopSettings, ServoLoop
from teleview.cell.robot.base import F64, Robot
from teleview.cell.vision import JumpGate, StereoVision
from teleview.common import keys, messages
from teleview.common.clock import answer_clock_query
from teleview.common.command_auth import CommandRefused, CommandVerifier, RefusalLog
from teleview.common.config import replaced
from teleview.common.handoff import Delay, InOrder, Latest, emit_when_due
from teleview.common.messages import M
from teleview.common.sections import ServoConfig
from teleview.common.service import ServiceBase
from teleview.common.session import COMMANDS, HOUSEKEEPING, publisher

log = logging.getLogger("teleview.servo")
STATE_PERIOD_S = 0.1
PROGRESS_PERIOD_S = 5.0  # how often the log says how far the arm is from the goal


def _six(v: F64) -> tuple[float, float, float, float, float, float]:
    a, b, c, d, e, f = (float(x) for x in v)
    return a, b, c, d, e, f


#: How often the servo's health (its counters, its peers) is published, beside its 10 Hz state.
HEALTH_PERIOD_S = 1.0


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


class ServoService(ServiceBase):
    def __init__(
        self,
        settings: ServoConfig,
        robot: Robot,
        goal: F64,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
        vision: StereoVision | None = None,
        verifier: CommandVerifier | None = None,
    ) -> None:
        """``verifier``: who may start and stop it (:mod:`teleview.common.command_auth`); None: anyone.
        ``settings``: the servo section, checked by its own constraints (a bad field is named)."""
        settings = self.settings = replaced(settings, name="servo")
        config = LoopSettings.of(settings)
        cell = settings.cell
        super().__init__("servo", cell, connect=connect, listen=listen, zenoh_config=zenoh_config)
        self.verifier = verifier
        if verifier is not None:  # a start signed for an earlier run of this service is another boot's
            verifier.boot_id = self.boot_id
        self.refused: Counter[str] = Counter()
        self._refusals = RefusalLog(logging.getLogger("teleview.servo"), "servo command")
        self.cell = keys.check_id(cell)
        self.vision = vision
        self._gate = JumpGate(robot.limits.speed, robot.limits.angular_speed)
        self._pair: Latest[tuple[bytes, int]] = Latest()  # the newest stereo JPEG, its capture time
        self.poses = self.pairs_received = self.pairs_measured = 0
        self.vision_age_ms: float | None = None
        self.vision_error: str | None = None
        self.robot, self.config = robot, config
        self.goal = np.asarray(goal, np.float64)
        self.loop = ServoLoop(robot, self.goal, config)
        self._lock = threading.Lock()
        self.rejected = 0
        self.engaged = False  # until vision's first pose after a start
        self.armed = settings.start_running  # a start command came (or the cell is simulated and starts so)
        self.max_pose_age_s = settings.max_pose_age if settings.max_pose_age is not None else 2 * config.t_d
        self._last_capture_ns = 0
        self.pose_faults: Counter[str] = Counter()

    def start(self) -> None:
        self.robot.connect()
        s = self.open()
        self._pub_state = publisher(s, keys.servo_state(self.cell), HOUSEKEEPING)
        self.declare(
            s.declare_subscriber(keys.servo_cmd(self.cell), self._on_cmd),
            # Its clock and boot, which a signed command is stamped for (as the onboard service's).
            s.declare_queryable(
                keys.clock(self.cell),
                functools.partial(answer_clock_query, rejected=self.clock_errors, boot_id=self.boot_id),
            ),
        )
        if self.vision is None:
            self.declare(s.declare_subscriber(keys.servo_pose(self.cell), self._on_pose))
        else:
            self._pub_pose = publisher(s, keys.servo_pose(self.cell), COMMANDS)
            self.declare(s.declare_subscriber(keys.stereo(self.cell), self._on_pair))
            self.spawn(self._vision_loop, "servo-vision")
        self.spawn(self._control_loop, "servo-control")
        self.spawn(self._state_loop, "servo-state")
        self.start_health(HEALTH_PERIOD_S, self._counters)
        self.announce_up()

    def _counters(self) -> dict[str, float | int | str]:
        return {
            "poses": self.poses,
            "pairs_received": self.pairs_received,
            "pairs_measured": self.pairs_measured,
            "rejected": self.rejected,
            **{f"refused_{k}": v for k, v in dict(self.refused).items()},
            **{f"pose_{k}": v for k, v in dict(self.pose_faults).items()},
            "armed": int(self.armed),
            "engaged": int(self.engaged),
            "vision_error": self.vision_error or "",
        }

    def _decoded(self, sample: zenoh.Sample, kind: type[M]) -> M | None:
        """The sample's message, or None (counted in ``rejected``) if it is not one."""
        try:
            return messages.decode(sample.payload.to_bytes(), kind)
        except messages.MessageError:
            self.rejected += 1
            return None

    def _on_pose(self, sample: zenoh.Sample) -> None:
        msg = self._decoded(sample, messages.ServoPose)
        if msg is None:
            return
        self._take_pose(np.array(msg.pose), msg.capture_ns)

    def _take_pose(self, pose: F64, capture_ns: int) -> None:
        # The capture stamp is the host clock's; the loop runs on the monotonic clock, so the capture time
        # is mapped by the age (the stereo source stamps on this host's clock, or one kept in step with it).
        now = time.monotonic()
        self.poses += 1
        age_s = (time.time_ns() - capture_ns) / 1e9
        self.vision_age_ms = age_s * 1000
        with self._lock:
            fault = self._pose_fault(capture_ns, age_s)
            if fault is not None:
                if self.engaged:
                    self.loop.stop(f"vision: {fault}", now)
                return
            self._last_capture_ns = capture_ns
            if not self.armed:
                return  # stopped until a start command: poses are watched, nothing moves
            if not self.engaged and self.loop.stopped is None:
                # Vision's first pose: the loop starts from the arm at rest where it is.
                self.loop.start(self.robot.tcp_pose(), now)
                self.engaged = True
                log.info(
                    "servo %s: vision is in; servoing towards %s", self.cell, np.round(self.goal, 4).tolist()
                )
            self.loop.on_pose(pose, now, captured_at=now - age_s)

    def _pose_fault(self, capture_ns: int, age_s: float) -> str | None:
        """Why a pose must not be taken (counted), or None: stamped at or before the last (a repeat, a
        replay, a clock that went back), or older than the most the loop takes as a dead time."""
        if age_s > self.max_pose_age_s:
            self.pose_faults["too_old"] += 1
            return f"a pose {age_s:.2f} s old (at most {self.max_pose_age_s:.2f} s)"
        if capture_ns <= self._last_capture_ns:
            self.pose_faults["repeated_stamp"] += 1
            return f"a pose stamped {(self._last_capture_ns - capture_ns) / 1e6:.0f} ms at or before the last"
        return None

    def _on_pair(self, sample: zenoh.Sample) -> None:
        attachment = sample.attachment
        try:
            header = messages.decode(
                b"" if attachment is None else attachment.to_bytes(), messages.FrameHeader
            )
        except messages.MessageError:  # no header, or not one
            self.rejected += 1
            return
        self.pairs_received += 1
        self._pair.put((sample.payload.to_bytes(), header.capture_ns))  # the newest only: vision keeps up

    def _vision_loop(self) -> None:
        assert self.vision is not None
        while not self._stop.is_set() and (pair := self._pair.take()) is not None:
            jpeg, capture_ns = pair
            image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            try:
                if image is None:
                    raise StereoCameraError("the stereo JPEG does not decode")
                left, right = split(np.asarray(image, np.uint8))
            except StereoCameraError as exc:
                self.rejected += 1
                self._vision_failed(str(exc))
                continue
            corrections = self.vision.recogniser.corrections
            self.pairs_measured += 1
            try:
                found = self.vision.measure(left, right)
            except (cv2.error, np.linalg.LinAlgError) as exc:
                # A pair OpenCV or the SVD cannot take must not end the vision thread: the watchdog
                # would stop the arm for good. It is a pair without a pose, and says why.
                log.exception("servo %s: measuring a pair failed", self.cell)
                self._vision_failed(f"measurement failed: {type(exc).__name__}")
                continue
            jump = None if found.pose is None else self._gate.admit(found.pose, capture_ns)
            if self.vision.recogniser.corrections != corrections:
                log.info(
                    "servo %s: online correction (the light changed): reference intensity now %.1f",
                    self.cell,
                    self.vision.recogniser.reference.intensity,
                )
            if found.pose is None or jump is not None:
                self._vision_failed(jump or found.reason or "no pose")
                continue
            if self.vision_error is not None:
                log.info("servo %s: vision has the target again", self.cell)
                self.vision_error = None
            self._take_pose(found.pose, capture_ns)  # first the loop, then whoever listens
            self._pub_pose.put(
                messages.encode(messages.ServoPose(capture_ns=capture_ns, pose=_six(found.pose)))
            )

    def _vision_failed(self, reason: str) -> None:
        if reason != self.vision_error:
            log.warning("servo %s: no pose from this pair: %s", self.cell, reason)
        self.vision_error = reason

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        if self.verifier is not None:
            attachment = sample.attachment
            try:
                self.verifier.check(
                    str(sample.key_expr),
                    sample.payload.to_bytes(),
                    None if attachment is None else attachment.to_bytes(),
                )
            except CommandRefused as exc:
                self.refused[exc.reason] += 1
                self._refusals.note(exc)
                return
        cmd = self._decoded(sample, messages.ServoCommand)
        if cmd is None:
            return
        now = time.monotonic()
        with self._lock:
            if cmd.action == "stop":
                self.engaged, self.armed = True, False  # a stop holds even before vision is in, until a start
                self.loop.stop(
                    f"stop command from {cmd.source or 'someone'}: {cmd.reason or 'no reason given'}", now
                )
            else:
                if cmd.goal is not None and not self._in_workspace(np.array(cmd.goal, np.float64)):
                    self.refused["goal_outside_workspace"] += 1
                    log.warning("servo %s: start refused: goal %s outside the workspace", self.cell, cmd.goal)
                    return
                if cmd.goal is not None:
                    self.goal = np.array(cmd.goal, np.float64)
                self.loop = ServoLoop(self.robot, self.goal, self.config)  # fresh: the old stop is over
                self.engaged, self.armed = False, True  # again from vision's next pose
                log.info("servo %s: start towards %s", self.cell, np.round(self.goal, 4).tolist())

    def _in_workspace(self, pose: F64) -> bool:
        lo, hi = np.array(self.config.workspace_min), np.array(self.config.workspace_max)
        return bool(np.all(pose[:3] >= lo) and np.all(pose[:3] <= hi))

    def _control_loop(self) -> None:
        period = 1.0 / self.config.control_hz
        next_at = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                if self.engaged:
                    self.loop.step(time.monotonic())
            next_at += period
            self._stop.wait(max(0.0, next_at - time.monotonic()))  # the control rate

    def state(self) -> messages.ServoState:
        with self._lock:
            tcp, goal, stopped = self.robot.tcp_pose(), self.goal.copy(), self.loop.stopped
            dead_time = self.loop.dead_time_s
        return messages.ServoState(
            stamp_ns=time.time_ns(),
            tcp=_six(tcp),
            goal=_six(goal),
            error_mm=float(np.linalg.norm(tcp[:3] - goal[:3]) * 1000),
            error_deg=float(np.degrees(np.linalg.norm(tcp[3:] - goal[3:]))),
            stopped=stopped,
            vision_error=self.vision_error,
            vision_age_ms=self.vision_age_ms,
            model_dead_time_ms=None if dead_time is None else dead_time * 1000,
        )

    def _state_loop(self) -> None:
        ticks, stopped = 0, None
        while not self._stop.wait(STATE_PERIOD_S):  # the state period
            state = self.state()
            self._pub_state.put(messages.encode(state))
            ticks += 1
            if state.stopped is not None and stopped is None:
                log.info(
                    "servo %s: stopped; so far %d pairs received, %d measured, %d poses taken",
                    self.cell,
                    self.pairs_received,
                    self.pairs_measured,
                    self.poses,
                )
            stopped = state.stopped
            if (
                ticks % round(PROGRESS_PERIOD_S / STATE_PERIOD_S) == 0
                and self.engaged
                and state.stopped is None
            ):
                log.info(
                    "servo %s: %.2f mm, %.3f° from the goal; poses %s ms old (the model's t_m: %s)%s",
                    self.cell,
                    state.error_mm,
                    state.error_deg,
                    _ms(state.vision_age_ms),
                    "-"
                    if self.config.controller != "smith"
                    else f"{_ms(state.model_dead_time_ms)} ms, "
                    + ("measured" if self.config.dead_time == "auto" else "fixed"),
                    f"; vision: {state.vision_error}" if state.vision_error else "",
                )

    def close(self) -> None:
        self.request_stop()
        self._pair.close()
        self.close_base(join_s=2.0)  # the loops end before the arm is let go
        self.robot.close()


class SimVision(ServiceBase):
    """The simulated cell's vision, as a service: each TCP pose the servo state carries (10 Hz, like a
    camera's frames) is published on ``servo/pose`` exactly ``delay_s`` after the arm was at it — the
    vision dead time, on the wire."""

    def __init__(
        self,
        cell: str,
        *,
        delay_s: float,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
    ) -> None:
        super().__init__(
            "sim-vision", cell, connect=connect, listen=listen, zenoh_config=zenoh_config, label="sim vision"
        )
        self.cell, self.delay_s = cell, delay_s
        self._line: InOrder[messages.ServoPose] = InOrder(delay=Delay(delay_s))

    def start(self) -> None:
        s = self.open()
        pub = publisher(s, keys.servo_pose(self.cell), COMMANDS)

        def emit(pose: messages.ServoPose) -> None:
            pub.put(messages.encode(pose))

        self.spawn(lambda: emit_when_due(self._line, emit), "sim-vision")
        self.declare(s.declare_subscriber(keys.servo_state(self.cell), self._on_state))
        self.announce_up(f"dead time {self.delay_s:.2f} s")

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = messages.decode(sample.payload.to_bytes(), messages.ServoState)
        except messages.MessageError:
            return
        self._line.put(messages.ServoPose(capture_ns=state.stamp_ns, pose=state.tcp), state.stamp_ns)

    def close(self) -> None:
        self._line.close()
        self.close_base()
