"""The robot interface the servo loop drives: a TCP velocity command with limits, the TCP pose, a stop.

Poses and velocities are UR-style 6-vectors [x, y, z, rx, ry, rz] in metres and an axis-angle rotation
vector (radians), in the robot's base frame.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class RobotError(RuntimeError):
    """The arm cannot be reached or refused a command; the message says which and why."""


class ProtectiveStop(RobotError):
    """The controller is in a protective or emergency stop: nothing moves until an operator clears it."""


@dataclass(frozen=True)
class Limits:
    """TCP speed (m/s, rad/s) and acceleration (m/s², rad/s²) limits the servo loop never exceeds."""

    speed: float = 0.05
    angular_speed: float = 0.3
    acceleration: float = 0.25


DEFAULT_LIMITS = Limits()


def clamp_velocity(v: F64, limits: Limits) -> F64:
    """``v`` scaled down (direction kept) so its linear and angular parts respect the speed limits."""
    out = np.asarray(v, np.float64).copy()
    if out.shape != (6,) or not np.all(np.isfinite(out)):
        raise RobotError(f"TCP velocity must be 6 finite numbers, got {v!r}")
    for part, limit in ((slice(0, 3), limits.speed), (slice(3, 6), limits.angular_speed)):
        norm = float(np.linalg.norm(out[part]))
        if norm > limit:
            out[part] *= limit / norm
    return out


class Robot(abc.ABC):
    """One arm. ``speed`` is called at the control rate from one thread."""

    limits: Limits

    @abc.abstractmethod
    def connect(self) -> None:
        """Reach the arm (and arm its watchdog); :class:`RobotError` naming it if that fails."""

    @abc.abstractmethod
    def tcp_pose(self) -> F64:
        """The actual TCP pose."""

    @abc.abstractmethod
    def speed(self, v: F64) -> None:
        """Move at TCP velocity ``v`` (clamped to the limits) until the next call; raises
        :class:`ProtectiveStop` when the controller has stopped the arm."""

    @abc.abstractmethod
    def stop(self, reason: str) -> None:
        """Decelerate to rest; safe to call at any time, and twice."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop and release the connection."""
