"""``teleview sim-gimbal``: a simulated gimbal device speaking MAVLink 2 over UDP.

It runs the gimbal dynamics, publishes ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (earth frame) at ``rate_hz``
and a heartbeat every second to whoever last sent it an accepted message, and follows
``GIMBAL_MANAGER_SET_PITCHYAW`` rate and angle set-points. With a signing key it signs what it sends and
refuses (and counts) anything unsigned or wrongly signed. Once a second it prints one status line.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from teleview.onboard.gimbal.mavlink_link import MavlinkLink, mavlink2
from teleview.sim.gimbal_dynamics import GimbalDynamics, GimbalDynamicsConfig, measure

MAV_COMP_ID_GIMBAL = 154
EARTH = mavlink2.GIMBAL_DEVICE_FLAGS_YAW_LOCK | mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME


class SimGimbalDevice:
    def __init__(
        self,
        *,
        listen: tuple[str, int],
        dynamics: GimbalDynamicsConfig,
        rate_hz: float = 100.0,
        key: bytes | None = None,
        system_id: int = 1,
        autopilot: bool = False,
        seed: int = 0,
        status_s: float = 1.0,
    ) -> None:
        if not 1 <= rate_hz <= 1000:
            raise ValueError(f"rate_hz must be in 1..1000, got {rate_hz}")
        if not status_s > 0:
            raise ValueError(f"status_s must be positive, got {status_s}")
        self.status_s = status_s
        self.link = MavlinkLink(
            bind=listen, peer=None, system_id=system_id, component_id=MAV_COMP_ID_GIMBAL, key=key, link_id=1
        )
        self.gimbal = GimbalDynamics(dynamics)
        self.noise_deg = dynamics.imu_noise_deg
        self.rate_hz = rate_hz
        self.autopilot = autopilot
        self._rng = np.random.default_rng(seed)
        self.commands = 0
        self.sent = 0

    def _handle(self, message: Any) -> None:
        if message.get_type() != "GIMBAL_MANAGER_SET_PITCHYAW":
            return
        self.commands += 1
        if math.isfinite(message.yaw_rate) and math.isfinite(message.pitch_rate):
            self.gimbal.command_rate(math.degrees(message.yaw_rate), math.degrees(message.pitch_rate))
        elif math.isfinite(message.yaw) and math.isfinite(message.pitch):
            self.gimbal.command_angle(math.degrees(message.yaw), math.degrees(message.pitch))

    def status(self) -> dict[str, Any]:
        return {
            "yaw_deg": round(self.gimbal.yaw_deg, 3),
            "pitch_deg": round(self.gimbal.pitch_deg, 3),
            "peer": None if self.link.peer is None else f"{self.link.peer[0]}:{self.link.peer[1]}",
            "commands": self.commands,
            "sent": self.sent,
            "rejected": dict(self.link.rejected),
        }

    def run(self, stop: threading.Event, report: Callable[[str], None]) -> None:
        """Until ``stop`` is set: the dynamics, the attitude stream, and a status line each second."""
        boot = time.monotonic()
        period = 1.0 / self.rate_hz
        next_tick = last = boot
        next_second = next_status = boot
        while not stop.is_set():
            for message, _ in self.link.poll(max(0.0, next_tick - time.monotonic())):
                self._handle(message)
            now = time.monotonic()
            if now < next_tick:
                continue
            next_tick = max(next_tick + period, now)
            self.gimbal.step(now - last)
            last = now
            boot_ms = int((now - boot) * 1000)
            q, rate = measure(self.gimbal.state(), self._rng, self.noise_deg)
            mav = self.link.mav
            sent = self.link.send(
                mav.gimbal_device_attitude_status_encode(
                    0, 0, boot_ms, EARTH, [float(v) for v in q], *map(float, rate), 0
                )
            )
            self.sent += int(sent)
            if self.autopilot:
                self.link.send(mav.attitude_quaternion_encode(boot_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            if now >= next_second:
                next_second += 1.0
                self.link.send(
                    mav.heartbeat_encode(
                        mavlink2.MAV_TYPE_GIMBAL,
                        mavlink2.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mavlink2.MAV_STATE_ACTIVE,
                    )
                )
            if now >= next_status:
                next_status += self.status_s
                report("sim-gimbal: " + json.dumps(self.status(), sort_keys=True))
        report("sim-gimbal: stopped " + json.dumps(self.status(), sort_keys=True))
        self.link.close()
