"""`make_autopilot`: the driver a configuration names, imported only when it is made."""

from __future__ import annotations

from teleview.common.devices import AutopilotConfig
from teleview.onboard.autopilot.base import Autopilot


def make_autopilot(config: AutopilotConfig) -> Autopilot:
    """The driver ``config`` names, imported only now."""
    from teleview.common import devices

    if isinstance(config, devices.SimAutopilot):
        from teleview.onboard.autopilot.sim import SimAutopilotDriver

        return SimAutopilotDriver(config)
    from teleview.onboard.autopilot.mavlink import MavlinkAutopilotDriver

    return MavlinkAutopilotDriver(config)
