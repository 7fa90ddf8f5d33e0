"""The simulated gimbal driver: the dynamics (``teleview.sim.gimbal_dynamics``) run in-process."""

from __future__ import annotations

import threading
import time

import numpy as np

from teleview.common.devices import SimGimbal
from teleview.common.geometry import Quat
from teleview.onboard.gimbal.base import AttitudeReading, Gimbal
from teleview.onboard.sample_loop import SampleLoop
from teleview.sim.gimbal_dynamics import GimbalDynamics, GimbalDynamicsConfig, measure


class SimGimbalDriver(Gimbal):
    """The dynamics run in-process at ``rate_hz``; samples are stamped when they are measured."""

    def __init__(self, config: SimGimbal, *, seed: int = 0) -> None:
        super().__init__()
        self.config = config
        self.dynamics = GimbalDynamics(
            GimbalDynamicsConfig(
                rate_limit_deg_s=config.rate_limit_deg_s,
                lag_s=config.lag_s,
                imu_noise_deg=config.imu_noise_deg,
            )
        )
        self._rng = np.random.default_rng(seed)
        self._loop = SampleLoop("sim-gimbal", config.rate_hz, self._sample)
        self._cmd_lock = threading.Lock()
        self.samples = 0

    def connect(self) -> None:
        self._loop.start()

    def _sample(self, dt_s: float) -> None:
        with self._cmd_lock:
            self.dynamics.step(dt_s)
            state = self.dynamics.state()
        q, rate = measure(state, self._rng, self.config.imu_noise_deg)
        self.samples += 1
        self._emit_attitude(AttitudeReading(time.time_ns(), q, rate))

    def close(self) -> None:
        self._loop.close()

    def pointing(self) -> Quat:
        """The true attitude: a still gimbal's picture stays the same while its IMU readings jitter (and
        the simulated camera renders a new picture only when what it shows moved)."""
        with self._cmd_lock:
            return self.dynamics.state().q

    def set_rates(self, yaw_deg_s: float, pitch_deg_s: float) -> None:
        with self._cmd_lock:
            self.dynamics.command_rate(yaw_deg_s, pitch_deg_s)

    def set_angles(self, yaw_deg: float, pitch_deg: float) -> None:
        with self._cmd_lock:
            self.dynamics.command_angle(yaw_deg, pitch_deg)

    def link(self) -> dict[str, float | int | str]:
        return {
            "driver": "sim",
            "state": "up" if self._loop.running else "down",
            "samples": self.samples,
        }
