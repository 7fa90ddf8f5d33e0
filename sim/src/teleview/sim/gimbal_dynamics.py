"""The simulated gimbal's dynamics: rate limit, first-order actuator lag, angle limits, IMU noise.

Yaw and pitch are the Z-Y-X angles of the gimbal body in the world (see ``teleview.common.geometry``);
roll is held level. Usable as plain objects offline and by the simulated gimbal driver
(``teleview.onboard.gimbal.sim``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from teleview.common.geometry import Quat, quat_from_euler, quat_from_rotvec, quat_multiply


@dataclass(frozen=True)
class GimbalDynamicsConfig:
    """Limits and imperfections of the simulated gimbal."""

    rate_limit_deg_s: float = 120.0
    lag_s: float = 0.05
    pitch_min_deg: float = -90.0
    pitch_max_deg: float = 30.0
    imu_noise_deg: float = 0.02
    angle_gain: float = 4.0  # 1/s: angle set-points are followed by a rate proportional to the error

    def __post_init__(self) -> None:
        if not self.rate_limit_deg_s > 0:
            raise ValueError(f"rate_limit_deg_s must be positive, got {self.rate_limit_deg_s}")
        if not self.lag_s >= 0:
            raise ValueError(f"lag_s must be >= 0, got {self.lag_s}")
        if not self.pitch_min_deg < self.pitch_max_deg:
            raise ValueError(
                f"pitch_min_deg {self.pitch_min_deg} must be below pitch_max_deg {self.pitch_max_deg}"
            )
        if not self.imu_noise_deg >= 0:
            raise ValueError(f"imu_noise_deg must be >= 0, got {self.imu_noise_deg}")


@dataclass(frozen=True)
class GimbalState:
    """True attitude (yaw, pitch in degrees; quaternion) and world-frame angular rate (rad/s)."""

    yaw_deg: float
    pitch_deg: float
    q: Quat
    rate: NDArray[np.float64]


class GimbalDynamics:
    """Integrates the gimbal's motion under rate or angle commands."""

    def __init__(
        self, config: GimbalDynamicsConfig | None = None, *, yaw_deg: float = 0.0, pitch_deg: float = 0.0
    ) -> None:
        self.config = config or GimbalDynamicsConfig()
        self.yaw_deg = yaw_deg
        self.pitch_deg = self._clamp_pitch(pitch_deg)
        self._rate = np.zeros(2)  # actual yaw, pitch rates, deg/s
        self._cmd_rate = np.zeros(2)
        self._target: tuple[float, float] | None = None

    def _clamp_pitch(self, pitch: float) -> float:
        return min(max(pitch, self.config.pitch_min_deg), self.config.pitch_max_deg)

    def command_rate(self, yaw_rate_deg_s: float, pitch_rate_deg_s: float) -> None:
        """Turn at these rates (clipped to the rate limit) until told otherwise."""
        self._target = None
        self._cmd_rate = np.array([yaw_rate_deg_s, pitch_rate_deg_s], dtype=np.float64)

    def command_angle(self, yaw_deg: float, pitch_deg: float) -> None:
        """Go to this attitude (pitch clipped to its limits)."""
        self._target = (yaw_deg, self._clamp_pitch(pitch_deg))

    def _commanded(self) -> NDArray[np.float64]:
        if self._target is None:
            cmd = self._cmd_rate
        else:
            dyaw = (self._target[0] - self.yaw_deg + 180.0) % 360.0 - 180.0
            cmd = self.config.angle_gain * np.array([dyaw, self._target[1] - self.pitch_deg])
        limit = self.config.rate_limit_deg_s
        return np.clip(cmd, -limit, limit)

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds."""
        if dt <= 0:
            return
        cmd = self._commanded()
        lag = self.config.lag_s
        alpha = 1.0 if lag == 0 else 1.0 - math.exp(-dt / lag)
        new_rate = self._rate + alpha * (cmd - self._rate)
        mean_rate = 0.5 * (self._rate + new_rate)
        self._rate = new_rate
        self.yaw_deg = (self.yaw_deg + mean_rate[0] * dt + 180.0) % 360.0 - 180.0
        pitch = self.pitch_deg + mean_rate[1] * dt
        clamped = self._clamp_pitch(pitch)
        if clamped != pitch:
            self._rate[1] = 0.0
        self.pitch_deg = clamped

    def state(self) -> GimbalState:
        """The true attitude and angular rate now."""
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        q = quat_from_euler(yaw, pitch, 0.0)
        yaw_rate, pitch_rate = np.radians(self._rate)
        # Z-Y-X: yaw turns about world down, pitch about the yawed right axis.
        rate = np.array([0.0, 0.0, yaw_rate]) + pitch_rate * np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        return GimbalState(self.yaw_deg, self.pitch_deg, q, rate)


def measure(
    state: GimbalState, rng: np.random.Generator, noise_deg: float
) -> tuple[Quat, NDArray[np.float64]]:
    """What the gimbal's IMU reports: the attitude turned by a small random rotation, and the rate."""
    if noise_deg <= 0:
        return state.q, state.rate
    tilt = rng.normal(0.0, math.radians(noise_deg), 3)
    q = quat_multiply(quat_from_rotvec(tilt), state.q)
    return q / np.linalg.norm(q), state.rate + rng.normal(0.0, math.radians(noise_deg), 3)
