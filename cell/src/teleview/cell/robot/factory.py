"""`make_robot`: the driver a configuration names, imported only when it is made (the interface in
:mod:`teleview.cell.robot.base` imports no driver, so no driver and its interface import each other)."""

from __future__ import annotations

from teleview.cell.robot.base import Robot
from teleview.common import cell_devices
from teleview.common.cell_devices import RobotConfig


def make_robot(config: RobotConfig, *, control_hz: float) -> Robot:
    """The driver ``config`` names (``type: sim``, ``type: ur``), imported only now."""
    if isinstance(config, cell_devices.SimRobotConfig):
        from teleview.cell.pose import ur_pose
        from teleview.cell.robot.sim import SimRobot

        return SimRobot(ur_pose(config.start), dt=1.0 / control_hz)
    from teleview.cell.robot.ur_rtde import UrRtdeRobot

    return UrRtdeRobot(config.host, control_period_s=1.0 / control_hz)
