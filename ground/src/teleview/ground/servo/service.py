"""``teleview servo``: the servo loop as a Zenoh service.

It takes the vision pose on ``teleview/{c}/servo/pose`` (the TCP pose vision measured, t_d late), runs one
controller per axis at the control rate on its own thread, drives the arm, publishes
``teleview/{c}/servo/state`` at 10 Hz, and obeys ``stop``/``start`` on ``teleview/{c}/servo/cmd``. Every stop
(command, vision watchdog, workspace, protective stop) is logged with its reason and published in the state.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import zenoh

from teleview.common import keys, messages
from teleview.common.session import COMMANDS, HOUSEKEEPING, close_session, open_session, publisher
from teleview.ground.servo.loop import ServoConfig, ServoLoop
from teleview.ground.servo.robot.base import F64, Robot

log = logging.getLogger("teleview.servo")
STATE_PERIOD_S = 0.1


def _six(v: F64) -> tuple[float, float, float, float, float, float]:
    a, b, c, d, e, f = (float(x) for x in v)
    return a, b, c, d, e, f


class ServoService:
    def __init__(
        self,
        cell: str,
        robot: Robot,
        goal: F64,
        config: ServoConfig,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
    ) -> None:
        self.cell = keys.check_id(cell)
        self.robot, self.config = robot, config
        self.goal = np.asarray(goal, np.float64)
        self.loop = ServoLoop(robot, self.goal, config)
        self._connect, self._listen = list(connect), list(listen)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._declared: list[Any] = []
        self._threads: list[threading.Thread] = []
        self.session: zenoh.Session | None = None
        self.rejected = 0
        self.engaged = False  # until vision's first pose

    def start(self) -> None:
        self.robot.connect()
        self.session = s = open_session(connect=self._connect, listen=self._listen)
        self._pub_state = publisher(s, keys.servo_state(self.cell), HOUSEKEEPING)
        self._declared += [
            s.declare_subscriber(keys.servo_pose(self.cell), self._on_pose),
            s.declare_subscriber(keys.servo_cmd(self.cell), self._on_cmd),
        ]
        for target, name in ((self._control_loop, "servo-control"), (self._state_loop, "servo-state")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        log.info("servo %s: up (listen %s, connect %s)", self.cell, self._listen or "-", self._connect or "-")

    def _on_pose(self, sample: zenoh.Sample) -> None:
        try:
            msg = messages.decode(sample.payload.to_bytes(), messages.ServoPose)
        except messages.MessageError:
            self.rejected += 1
            return
        now = time.monotonic()
        with self._lock:
            if not self.engaged and self.loop.stopped is None:
                # Vision's first pose: the loop starts from the arm at rest where it is.
                self.loop.start(self.robot.tcp_pose(), now)
                self.engaged = True
                log.info(
                    "servo %s: vision is in; servoing towards %s", self.cell, np.round(self.goal, 4).tolist()
                )
            self.loop.on_pose(np.array(msg.pose), now)

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        try:
            cmd = messages.decode(sample.payload.to_bytes(), messages.ServoCommand)
        except messages.MessageError:
            self.rejected += 1
            return
        now = time.monotonic()
        with self._lock:
            if cmd.action == "stop":
                self.engaged = True  # a stop holds even before vision is in
                self.loop.stop(
                    f"stop command from {cmd.source or 'someone'}: {cmd.reason or 'no reason given'}", now
                )
            else:
                if cmd.goal is not None:
                    self.goal = np.array(cmd.goal, np.float64)
                self.loop = ServoLoop(self.robot, self.goal, self.config)  # fresh: the old stop is over
                self.engaged = False  # again from vision's next pose
                log.info("servo %s: start towards %s", self.cell, np.round(self.goal, 4).tolist())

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
        return messages.ServoState(
            stamp_ns=time.time_ns(),
            tcp=_six(tcp),
            goal=_six(goal),
            error_mm=float(np.linalg.norm(tcp[:3] - goal[:3]) * 1000),
            error_deg=float(np.degrees(np.linalg.norm(tcp[3:] - goal[3:]))),
            stopped=stopped,
        )

    def _state_loop(self) -> None:
        while not self._stop.wait(STATE_PERIOD_S):  # the state period
            self._pub_state.put(messages.encode(self.state()))

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(2.0)
        self.robot.close()
        close_session(self.session, self._declared)
        self.session = None
        log.info("servo %s: stopped", self.cell)


class SimVision:
    """The simulated cell's vision, as a service: each TCP pose the servo state carries (10 Hz, like a
    camera's frames) is published on ``servo/pose`` exactly ``delay_s`` after the arm was at it — the
    vision dead time, on the wire."""

    def __init__(self, cell: str, *, delay_s: float, connect: Sequence[str] = ()) -> None:
        self.cell, self.delay_s = cell, delay_s
        self._connect = list(connect)
        self._cond = threading.Condition()
        self._in_flight: list[tuple[float, messages.ServoPose]] = []
        self._stop = threading.Event()
        self.session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self.session = s = open_session(connect=self._connect)
        self._pub = publisher(s, keys.servo_pose(self.cell), COMMANDS)
        self._declared.append(s.declare_subscriber(keys.servo_state(self.cell), self._on_state))
        self._thread = threading.Thread(target=self._run, name="sim-vision", daemon=True)
        self._thread.start()
        log.info("sim vision %s: up (dead time %.2f s)", self.cell, self.delay_s)

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = messages.decode(sample.payload.to_bytes(), messages.ServoState)
        except messages.MessageError:
            return
        age_s = (time.time_ns() - state.stamp_ns) / 1e9
        due = time.monotonic() + self.delay_s - age_s
        with self._cond:
            self._in_flight.append((due, messages.ServoPose(capture_ns=state.stamp_ns, pose=state.tcp)))
            self._cond.notify()

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                now = time.monotonic()
                due = [p for t, p in self._in_flight if t <= now]
                self._in_flight = [(t, p) for t, p in self._in_flight if t > now]
                if not due:
                    wait = min((t for t, _ in self._in_flight), default=now + 0.2) - now
                    self._cond.wait(max(0.0, min(wait, 0.2)))  # until the next is due, or a new one
                    continue
            for pose in due:
                self._pub.put(messages.encode(pose))

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(2.0)
        close_session(self.session, self._declared)
