"""The servo loop: one controller per pose axis (cascaded Smith predictor, or the P baseline) between the
late vision pose and the arm's TCP velocity, with the safety rules of design §5: TCP speed and acceleration
limits (in the robot driver), a workspace box, a vision watchdog, and a stop command. Every stop is logged
with its reason.

Axes are the UR pose vector [x, y, z, rx, ry, rz]; the plant of each is an integrator (velocity command
to position) seen through the vision dead time, so each axis is seed 001's G = e^(-t_d s)/s. The
predictor's model dead time is by default the measured age of the pose being applied (its capture time,
on the loop's clock), since the real dead time is whatever encoding, transfer and perception took on
top of the camera's delay; a fixed t_m is the alternative.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from teleview.cell.control import CascadeSmith, PController, tune
from teleview.cell.robot.base import F64, ProtectiveStop, Robot
from teleview.common.sections import ServoConfig

log = logging.getLogger("teleview.servo")
MAX_POSE_AGE_S = 10.0  # older than this, a pose's capture time is a clock that is off


@dataclass(frozen=True)
class LoopSettings:
    control_hz: float = 50.0
    controller: str = "smith"  # or "p"
    lam: float = 2.0  # slow enough that a 100 mm step stays under the 0.05 m/s TCP limit
    t_d: float = 2.5  # the vision dead time the tuning assumes
    dead_time: float | Literal["auto"] = "auto"  # the predictor model's t_m; auto: each pose's measured age
    k_c2: float | None = None  # default 1/(2 t_d)
    k_p: float = 0.18
    vision_timeout: float = 0.5  # s without a pose before the arm stops
    workspace_min: tuple[float, float, float] = (-0.8, -0.8, 0.0)
    workspace_max: tuple[float, float, float] = (0.8, 0.8, 0.9)

    @staticmethod
    def of(servo: ServoConfig) -> LoopSettings:
        """The loop's settings from the servo section (the rest at their defaults)."""
        return LoopSettings(
            controller=servo.controller,
            lam=servo.lam,
            t_d=servo.t_d,
            dead_time=servo.dead_time,
            vision_timeout=servo.vision_timeout,
            workspace_min=servo.workspace_min,
            workspace_max=servo.workspace_max,
        )

    @property
    def model_t_m(self) -> float | None:
        """The predictor's fixed model dead time t_m (s), or None: each pose's measured age."""
        return None if self.dead_time == "auto" else self.dead_time


@dataclass
class ServoLoop:
    robot: Robot
    desired: F64
    config: LoopSettings = field(default_factory=LoopSettings)

    def __post_init__(self) -> None:
        dt = 1.0 / self.config.control_hz
        c = self.config
        if c.controller == "smith":
            gains = tune(c.lam, c.t_d, k_c2=c.k_c2)
            self.axes: list[CascadeSmith | PController] = [
                CascadeSmith(gains, dt=dt, t_m=c.model_t_m, horizon_s=MAX_POSE_AGE_S) for _ in range(6)
            ]
        elif c.controller == "p":
            self.axes = [PController(c.k_p) for _ in range(6)]
        else:
            raise ValueError(f"controller {c.controller!r}: 'smith' or 'p'")
        self.desired = np.asarray(self.desired, np.float64)
        self.measured: F64 | None = None
        self.measured_at: float | None = None  # the capture time of ``measured``, on the loop's clock
        self._implausible: str | None = None
        self.origin = np.zeros(6)
        self.last_pose_at: float | None = None
        self.stopped: str | None = None
        self.stops: list[tuple[float, str]] = []

    def start(self, pose: F64, now: float) -> None:
        """Begin at rest at ``pose``. Each axis works in deviations from it, as seed 001's step responses
        do from zero: the predictor's inner loop pulls its model output towards the PI output, so an
        absolute start value would read as a step of its own."""
        for axis in self.axes:
            axis.reset(0.0)
        self.origin = np.asarray(pose, np.float64).copy()
        self.measured = np.asarray(pose, np.float64).copy()
        self.measured_at = self.last_pose_at = now
        self.stopped = None

    @property
    def dead_time_s(self) -> float | None:
        """The model dead time the last step used (the applied pose's age, or the fixed t_m); None for P."""
        axis = self.axes[0]
        return axis.dead_time_s if isinstance(axis, CascadeSmith) else None

    def on_pose(self, pose: F64, now: float, *, captured_at: float) -> None:
        """A pose from vision (the TCP pose it implies, t_d late), captured at ``captured_at`` on the clock
        of ``now``; NaN or wrong shapes are not poses. A capture time in the future or more than
        MAX_POSE_AGE_S back is a clock that is off, not an age: the pose is taken as t_d old, and logged."""
        p = np.asarray(pose, np.float64)
        if p.shape == (6,) and np.all(np.isfinite(p)):
            age = now - captured_at
            implausible = None if 0.0 <= age <= MAX_POSE_AGE_S else f"{age * 1000:.0f} ms"
            if implausible is not None:
                if self._implausible is None:
                    log.warning(
                        "servo: a pose %s old cannot be (clocks out of step?); taken as t_d = %.2f s old",
                        implausible,
                        self.config.t_d,
                    )
                captured_at = now - self.config.t_d
            self._implausible = implausible
            self.measured, self.measured_at = p, captured_at
            self.last_pose_at = now

    def stop(self, reason: str, now: float) -> None:
        if self.stopped is None:
            self.stopped = reason
            self.stops.append((now, reason))
            log.warning("servo: stop (%s)", reason)
        self.robot.stop(reason)

    def step(self, now: float) -> F64 | None:
        """One control period: the velocity commanded, or None when stopped."""
        if self.stopped is not None:
            return None
        if self.measured is None or self.measured_at is None or self.last_pose_at is None:
            self.stop("no pose from vision yet", now)
            return None
        if now - self.last_pose_at > self.config.vision_timeout:
            self.stop(f"vision watchdog: no valid pose for {now - self.last_pose_at:.2f} s", now)
            return None
        tcp = self.robot.tcp_pose()
        lo, hi = np.array(self.config.workspace_min), np.array(self.config.workspace_max)
        if np.any(tcp[:3] < lo) or np.any(tcp[:3] > hi):
            self.stop(f"workspace: TCP at {np.round(tcp[:3], 3).tolist()} outside the box", now)
            return None
        r, y = self.desired - self.origin, self.measured - self.origin
        v = np.array(
            [
                a.step(float(ri), float(yi), now=now, measured_at=self.measured_at)
                for a, ri, yi in zip(self.axes, r, y, strict=True)
            ]
        )
        try:
            self.robot.speed(v)
        except ProtectiveStop as exc:
            self.stop(str(exc), now)
            return None
        return v
