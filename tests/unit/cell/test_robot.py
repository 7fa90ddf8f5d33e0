"""The robot drivers. ``ur_rtde`` is tested against a fake whose every method exists, with the same
parameters, on the real ``rtde_control``/``rtde_receive`` classes (no UR controller runs here): the call
sequence sets the watchdog, kicks it with every speedL within limits, stops on close and on each fault.
``sim`` integrates with speed and acceleration limits and a command dead time."""

from __future__ import annotations

import inspect
import re
from typing import Any

import numpy as np
import pytest
import rtde_control
import rtde_receive

from teleview.cell.robot.base import Limits, ProtectiveStop, RobotError, clamp_velocity
from teleview.cell.robot.sim import SimRobot
from teleview.cell.robot.ur_rtde import UrRtdeRobot


def real_parameters(cls: type, name: str) -> list[str]:
    """Parameter names from the pybind11 signature line of the real method."""
    doc = (getattr(cls, name).__doc__ or "").splitlines()[0]
    inside = re.search(r"\((.*)\)", doc)
    assert inside, doc
    return [p.split(":")[0].strip() for p in inside.group(1).split(",") if p.strip()][1:]  # drop self


class Fake:
    """Records calls; each method must exist on ``real`` with the same parameter names."""

    real: type

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        self.connected = True
        self.protective = False

    def _record(self, name: str, *args: Any) -> None:
        assert hasattr(self.real, name), f"{self.real.__name__} has no {name}"
        ours = list(inspect.signature(getattr(type(self), name)).parameters)[1:]
        assert ours == real_parameters(self.real, name)[: len(ours)], (name, ours)
        self.calls.append((name, args))

    def isConnected(self) -> bool:
        self._record("isConnected")
        return self.connected

    def reconnect(self) -> bool:
        self._record("reconnect")
        self.connected = True
        return True

    def disconnect(self) -> None:
        self._record("disconnect")


class FakeControl(Fake):
    real = rtde_control.RTDEControlInterface

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self._record("setWatchdog", min_frequency)
        return True

    def kickWatchdog(self) -> bool:
        self._record("kickWatchdog")
        return True

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        self._record("speedL", xd, acceleration, time)
        return True

    def speedStop(self, a: float = 10.0) -> bool:
        self._record("speedStop", a)
        return True

    def stopScript(self) -> None:
        self._record("stopScript")


class FakeReceive(Fake):
    real = rtde_receive.RTDEReceiveInterface

    def getActualTCPPose(self) -> list[float]:
        self._record("getActualTCPPose")
        return [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]

    def isProtectiveStopped(self) -> bool:
        self._record("isProtectiveStopped")
        return self.protective

    def isEmergencyStopped(self) -> bool:
        self._record("isEmergencyStopped")
        return False


def robot() -> tuple[UrRtdeRobot, FakeControl, FakeReceive]:
    control, receive = FakeControl(), FakeReceive()
    r = UrRtdeRobot(
        "192.0.2.1", limits=Limits(speed=0.05, angular_speed=0.3), interfaces=lambda host: (control, receive)
    )
    return r, control, receive


def names(fake: Fake) -> list[str]:
    return [n for n, _ in fake.calls if n != "isConnected"]


def test_watchdog_speed_within_limits_and_stop_on_close() -> None:
    r, control, receive = robot()
    r.connect()
    assert names(control) == ["setWatchdog"]
    r.speed(np.array([1.0, 0, 0, 0, 0, 2.0]))  # far over the limits
    kick, (_, (xd, acc, t)) = control.calls[-2], control.calls[-1]
    assert kick[0] == "kickWatchdog" and control.calls[-1][0] == "speedL"
    assert np.linalg.norm(xd[:3]) == pytest.approx(0.05) and np.linalg.norm(xd[3:]) == pytest.approx(0.3)
    assert acc == 0.25 and t == pytest.approx(0.02)
    assert r.tcp_pose().tolist() == [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]
    r.close()
    assert names(control)[-3:] == ["speedStop", "stopScript", "disconnect"]
    assert names(receive)[-1] == "disconnect" and r.stops == ["closing"]


def test_a_protective_stop_stops_and_raises() -> None:
    r, control, receive = robot()
    r.connect()
    receive.protective = True
    with pytest.raises(ProtectiveStop):
        r.speed(np.zeros(6))
    assert names(control)[-1] == "speedStop" and "speedL" not in names(control)
    assert r.stops == ["protective stop on the controller"]


def test_a_lost_connection_reconnects_and_rearms_the_watchdog() -> None:
    r, control, _ = robot()
    r.connect()
    control.connected = False
    r.speed(np.zeros(6))
    assert names(control)[1:4] == ["reconnect", "setWatchdog", "kickWatchdog"]


def test_unreachable_controller_and_bad_velocities_name_the_problem() -> None:
    def refuse(host: str) -> tuple[Any, Any]:
        raise RuntimeError("Connection refused")

    with pytest.raises(RobotError, match=r"192\.0\.2\.9: Connection refused"):
        UrRtdeRobot("192.0.2.9", interfaces=refuse).connect()
    with pytest.raises(RobotError, match="6 finite numbers"):
        clamp_velocity(np.array([np.nan] * 6), Limits())


def test_sim_respects_limits_and_the_command_dead_time() -> None:
    sim = SimRobot(limits=Limits(speed=0.05, acceleration=0.25), dt=0.02, command_delay_s=0.1)
    for _ in range(5):
        sim.speed(np.array([1.0, 0, 0, 0, 0, 0]))
    assert sim.tcp_pose()[0] == 0.0  # still inside the 100 ms dead time
    for _ in range(100):
        sim.speed(np.array([1.0, 0, 0, 0, 0, 0]))
    assert sim.velocity[0] == pytest.approx(0.05) and sim.peak_acceleration <= 0.25 + 1e-9
    sim.disturbance[1] = 0.01
    before = sim.tcp_pose()[1]
    sim.speed(np.zeros(6))
    assert sim.tcp_pose()[1] > before  # the injected disturbance moves it
    sim.stop("test")
    assert sim.velocity.tolist() == [0.0] * 6 and sim.stops == ["test"]
