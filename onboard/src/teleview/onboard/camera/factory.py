"""`make_camera`: the driver a configuration names, imported only when it is made (the interface in
:mod:`teleview.onboard.camera.base` imports no driver, so no driver and its interface import each other)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from teleview.common.devices import CameraConfig

if TYPE_CHECKING:
    from teleview.onboard.camera.sim import SimSources
from teleview.onboard.camera.base import Camera, CameraError


def make_camera(name: str, config: CameraConfig, *, sources: SimSources | None = None) -> Camera:
    """The driver ``config`` names, imported only now (the ground never imports Jetson drivers)."""
    from teleview.common import devices

    if isinstance(config, devices.SimCamera):
        from teleview.onboard.camera.sim import SimCameraDriver

        if sources is None:
            raise CameraError(f"{name}: the sim camera needs the simulated rig's attitude sources")
        return SimCameraDriver(name, config, sources)
    if isinstance(config, devices.V4l2Camera):
        from teleview.onboard.camera.v4l2 import V4l2CameraDriver

        return V4l2CameraDriver(name, config)
    if isinstance(config, devices.GstreamerCamera):
        from teleview.onboard.camera.gstreamer import GstreamerCameraDriver

        return GstreamerCameraDriver(name, config)
    from teleview.onboard.camera.replay import ReplayCameraDriver

    return ReplayCameraDriver(name, config)
