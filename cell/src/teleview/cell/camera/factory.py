"""`make_stereo_camera`: the driver a configuration names, imported only when it is made (the interface in
:mod:`teleview.cell.camera.base` imports no driver, so no driver and its interface import each other)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from teleview.common import cell_devices

if TYPE_CHECKING:
    from teleview.cell.sim_cell import SimCell
    from teleview.common.cell_devices import StereoCameraConfig
from teleview.cell.camera.base import StereoCamera


def make_stereo_camera(config: StereoCameraConfig, *, sim_cell: SimCell | None = None) -> StereoCamera:
    """The driver ``config`` names (``type: sim``: the simulated cell, ``sim_cell`` or the default one;
    ``type: v4l2``: one device with both halves side by side, or two), imported only now."""
    if isinstance(config, cell_devices.SimStereoConfig):
        from teleview.cell.camera.sim import SimStereoCamera
        from teleview.cell.sim_cell import SimCell

        return SimStereoCamera(sim_cell if sim_cell is not None else SimCell())
    from teleview.cell.camera.v4l2 import V4l2StereoCamera

    return V4l2StereoCamera(
        config.left, config.right, width=config.width, height=config.height, fps=config.fps
    )
