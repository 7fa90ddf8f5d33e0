"""The simulated arm: TCP kinematics under velocity commands with speed and acceleration limits, a
command dead time, and an injectable disturbance velocity (seed 001's load disturbance)."""

from __future__ import annotations

import threading
from collections import deque

import numpy as np

from teleview.cell.robot.base import DEFAULT_LIMITS, F64, Limits, Robot, clamp_velocity


class SimRobot(Robot):
    """Integrates the TCP pose at the rate ``speed`` is called (``dt`` per call)."""

    def __init__(
        self,
        pose: F64 | None = None,
        *,
        limits: Limits = DEFAULT_LIMITS,
        dt: float = 0.02,
        command_delay_s: float = 0.0,
    ) -> None:
        self.limits, self.dt = limits, dt
        self.pose = np.zeros(6) if pose is None else np.asarray(pose, np.float64).copy()
        self.velocity = np.zeros(6)
        self.disturbance = np.zeros(6)
        self._queue: deque[F64] = deque([np.zeros(6)] * round(command_delay_s / dt))
        self._lock = threading.Lock()
        self.stops: list[str] = []
        self.peak_acceleration = 0.0

    def connect(self) -> None:
        """Nothing to reach."""

    def tcp_pose(self) -> F64:
        with self._lock:
            return self.pose.copy()

    def speed(self, v: F64) -> None:
        with self._lock:
            self._queue.append(clamp_velocity(v, self.limits))
            self._advance(self._queue.popleft())

    def _advance(self, target: F64) -> None:
        # Acceleration-limited approach to the commanded velocity (linear part and angular part alike).
        dv = target - self.velocity
        max_dv = self.limits.acceleration * self.dt
        norm = float(np.linalg.norm(dv[:3]))
        if norm > max_dv:
            dv[:3] *= max_dv / norm
        norm_w = float(np.linalg.norm(dv[3:]))
        if norm_w > max_dv * 4:  # angular acceleration: rad/s² at four times the linear m/s²
            dv[3:] *= max_dv * 4 / norm_w
        self.peak_acceleration = max(self.peak_acceleration, float(np.linalg.norm(dv[:3])) / self.dt)
        self.velocity = self.velocity + dv
        self.pose = self.pose + (self.velocity + self.disturbance) * self.dt

    def stop(self, reason: str) -> None:
        with self._lock:
            self.stops.append(reason)
            self._queue = deque([np.zeros(6)] * len(self._queue))
            self.velocity = np.zeros(6)

    def close(self) -> None:
        self.stop("closing")
