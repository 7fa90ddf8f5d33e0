"""`make_gimbal`: the driver a configuration names, imported only when it is made (the interface in
:mod:`teleview.onboard.gimbal.base` imports no driver, so no driver and its interface import each other)."""

from __future__ import annotations

from teleview.common.devices import GimbalConfig
from teleview.onboard.gimbal.base import Gimbal


def make_gimbal(config: GimbalConfig) -> Gimbal:
    """The driver ``config`` names, imported only now."""
    from teleview.common import devices

    if isinstance(config, devices.SimGimbal):
        from teleview.onboard.gimbal.sim import SimGimbalDriver

        return SimGimbalDriver(config)
    from teleview.onboard.gimbal.mavlink import MavlinkGimbalDriver

    return MavlinkGimbalDriver(config)
