"""A real UR5 through ur_rtde: ``RTDEControlInterface.speedL`` for TCP velocity, ``RTDEReceiveInterface.
getActualTCPPose`` for the pose, the controller's RTDE watchdog (``setWatchdog``/``kickWatchdog``: if the
servo process stops kicking, the controller stops the arm on its own), protective-stop detection, and
reconnection. The arm is stopped on close and on every fault."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from teleview.cell.robot.base import (
    DEFAULT_LIMITS,
    F64,
    Limits,
    ProtectiveStop,
    Robot,
    RobotError,
    clamp_velocity,
)

log = logging.getLogger("teleview.servo.robot")


def _real_interfaces(host: str) -> tuple[Any, Any]:
    import rtde_control  # noqa: PLC0415 - only this driver needs the UR libraries
    import rtde_receive  # noqa: PLC0415

    return rtde_control.RTDEControlInterface(host), rtde_receive.RTDEReceiveInterface(host)


class UrRtdeRobot(Robot):
    def __init__(
        self,
        host: str,
        *,
        limits: Limits = DEFAULT_LIMITS,
        watchdog_hz: float = 10.0,
        control_period_s: float = 0.02,
        interfaces: Callable[[str], tuple[Any, Any]] = _real_interfaces,
    ) -> None:
        self.host, self.limits = host, limits
        self.watchdog_hz = watchdog_hz
        self.control_period_s = control_period_s
        self._interfaces = interfaces
        self._control: Any = None
        self._receive: Any = None
        self.stops: list[str] = []

    def connect(self) -> None:
        try:
            self._control, self._receive = self._interfaces(self.host)
        except RuntimeError as exc:  # what ur_rtde raises when the controller does not answer
            raise RobotError(f"UR controller at {self.host}: {exc}") from exc
        if not self._control.setWatchdog(self.watchdog_hz):
            raise RobotError(f"UR controller at {self.host}: the RTDE watchdog could not be set")
        log.info("robot %s: connected, watchdog %.0f Hz", self.host, self.watchdog_hz)

    def _ensure_connected(self) -> None:
        if self._control is None or self._receive is None:
            raise RobotError(f"UR controller at {self.host}: not connected")
        if not (self._control.isConnected() and self._receive.isConnected()):
            log.warning("robot %s: connection lost; reconnecting", self.host)
            if not (self._control.reconnect() and self._receive.reconnect()):
                raise RobotError(f"UR controller at {self.host}: connection lost and reconnecting failed")
            self._control.setWatchdog(self.watchdog_hz)

    def tcp_pose(self) -> F64:
        self._ensure_connected()
        return np.asarray(self._receive.getActualTCPPose(), np.float64)

    def speed(self, v: F64) -> None:
        self._ensure_connected()
        if self._receive.isProtectiveStopped() or self._receive.isEmergencyStopped():
            self.stop("protective stop on the controller")
            raise ProtectiveStop(f"UR controller at {self.host}: protective or emergency stop")
        cmd = clamp_velocity(v, self.limits)
        self._control.kickWatchdog()
        if not self._control.speedL([float(x) for x in cmd], self.limits.acceleration, self.control_period_s):
            self.stop("speedL refused")
            raise RobotError(f"UR controller at {self.host}: speedL refused {cmd.round(4).tolist()}")

    def stop(self, reason: str) -> None:
        self.stops.append(reason)
        log.warning("robot %s: stop (%s)", self.host, reason)
        if self._control is not None:
            try:
                self._control.speedStop(max(self.limits.acceleration, 1.0))
            except RuntimeError as exc:  # the controller is gone: its watchdog stops the arm
                log.error(
                    "robot %s: speedStop failed (%s); the RTDE watchdog will stop the arm", self.host, exc
                )

    def close(self) -> None:
        if self._control is not None:
            self.stop("closing")
            self._control.stopScript()
            self._control.disconnect()
        if self._receive is not None:
            self._receive.disconnect()
        self._control = self._receive = None
