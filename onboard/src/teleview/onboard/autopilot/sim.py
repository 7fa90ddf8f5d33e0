"""The simulated autopilot driver: the vehicle's wander (``teleview.sim.vehicle``) run in-process."""

from __future__ import annotations

import threading
import time

from teleview.common.devices import SimAutopilot
from teleview.onboard.autopilot.base import F64, Autopilot, PoseReading, RangeReading
from teleview.onboard.sample_loop import SampleLoop
from teleview.sim.vehicle import VehicleWander, WanderConfig, range_to_plane

#: The simulated rangefinder looks north, along the inspection plane's normal.
RANGE_NORMAL = (1.0, 0.0, 0.0)


class SimAutopilotDriver(Autopilot):
    """The wander stepped at ``rate_hz``; each pose is stamped when it is sampled, the range with it."""

    def __init__(self, config: SimAutopilot) -> None:
        super().__init__()
        self.config = config
        wander = WanderConfig(
            spread_m=config.spread_m, time_s=config.wander_s, velocity_m_s=config.velocity_m_s
        )
        self.vehicle = VehicleWander(wander, seed=config.seed)
        self._loop = SampleLoop("sim-autopilot", config.rate_hz, self._sample)
        self._state_lock = threading.Lock()
        self.samples = 0

    def connect(self) -> None:
        self._loop.start()

    def _sample(self, dt_s: float) -> None:
        with self._state_lock:
            self.vehicle.step(dt_s)
            position, velocity = self.vehicle.position.copy(), self.vehicle.velocity.copy()
        stamp = time.time_ns()
        if self.config.range_plane_m is not None:
            self._emit_range(
                RangeReading(stamp, range_to_plane(position, RANGE_NORMAL, self.config.range_plane_m))
            )
        self.samples += 1
        self._emit_pose(PoseReading(stamp, position, velocity, source="sim"))

    def centre(self) -> F64:
        """The true position (what the simulated cameras render from)."""
        with self._state_lock:
            return self.vehicle.position.copy()

    def close(self) -> None:
        self._loop.close()

    def link(self) -> dict[str, float | int | str]:
        return {"driver": "sim", "state": "up" if self._loop.running else "down", "samples": self.samples}
