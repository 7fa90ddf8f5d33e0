"""The simulated vehicle's motion: a hover wander about a point that moves at a commanded velocity, and a
rangefinder to the inspection plane.

The wander is a critically damped spring driven by white acceleration noise (a multirotor's position
hold in gusty air): smooth, with a velocity at every instant, and a stationary spread of ``spread_m``
(1 sigma, per horizontal axis; a third of it vertically) over a correlation time of ``time_s``. The
world frame is local NED (x north, y east, z down), its origin the point the vehicle first held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class WanderConfig:
    spread_m: float = 0.1
    time_s: float = 3.0
    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not 0 <= self.spread_m <= 10:
            raise ValueError(f"wander spread must be within 0..10 m, got {self.spread_m}")
        if not 0.1 <= self.time_s <= 600:
            raise ValueError(f"wander time must be within 0.1..600 s, got {self.time_s}")
        if not all(math.isfinite(v) and abs(v) <= 20 for v in self.velocity_m_s):
            raise ValueError(f"commanded velocity must be within ±20 m/s per axis, got {self.velocity_m_s}")


class VehicleWander:
    """The vehicle's true position and velocity, stepped by :meth:`step`."""

    def __init__(self, config: WanderConfig, *, seed: int = 0) -> None:
        self.config = config
        self._rng = np.random.default_rng(seed)
        self.hold = np.zeros(3)  # where the position hold aims: moves at the commanded velocity
        self.offset = np.zeros(3)  # the wander about it
        self.offset_velocity = np.zeros(3)
        self.commanded = np.asarray(config.velocity_m_s, np.float64)

    @property
    def position(self) -> F64:
        return self.hold + self.offset

    @property
    def velocity(self) -> F64:
        return self.commanded + self.offset_velocity

    def command_velocity(self, velocity: tuple[float, float, float]) -> None:
        self.commanded = np.asarray(velocity, np.float64)

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds (semi-implicit Euler; steps up to a tenth of the wander's time)."""
        if dt <= 0:
            return
        self.hold = self.hold + self.commanded * dt
        spread = self.config.spread_m
        if spread == 0:
            return
        w = 1.0 / self.config.time_s
        # A critically damped oscillator's stationary position variance is q² / (4 w³).
        q = spread * math.sqrt(4 * w**3) * np.array([1.0, 1.0, 1.0 / 3.0])
        steps = max(1, math.ceil(dt / (0.1 * self.config.time_s)))
        h = dt / steps
        for _ in range(steps):
            accel = -(w**2) * self.offset - 2 * w * self.offset_velocity
            noise = q * self._rng.normal(0.0, 1.0, 3) / math.sqrt(h)
            self.offset_velocity = self.offset_velocity + (accel + noise) * h
            self.offset = self.offset + self.offset_velocity * h


def range_to_plane(position: F64, normal: tuple[float, float, float], distance_m: float) -> float:
    """A rangefinder's reading along the plane's normal from ``position`` (m; <= 0 once past it)."""
    return float(distance_m - np.asarray(normal, np.float64) @ position)
