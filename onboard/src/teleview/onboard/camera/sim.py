"""Exact renderers of the simulated rig: the PTZ view and the (dual-)fisheye omni image at any attitude.

Plain functions, usable offline (the evaluation and tests) and by the simulated camera driver. Each
pixel's ray is cast into :class:`~teleview.onboard.camera.sim_world.World`; rays in the camera frame are
cached per camera model and size, so a render costs one rotation and one texture lookup.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import DualFisheye, KannalaBrandt, ZoomPinhole, pinhole_rays, pixel_grid
from teleview.common.geometry import Mat3, Quat, optical_rotation
from teleview.common.images import Image
from teleview.onboard.camera.sim_world import World

F64 = NDArray[np.float64]


@functools.lru_cache(maxsize=16)
def _pinhole_rays(k_bytes: bytes, width: int, height: int) -> F64:
    k = np.frombuffer(k_bytes, dtype=np.float64).reshape(3, 3)
    return pinhole_rays(k, pixel_grid(width, height))


@functools.lru_cache(maxsize=4)
def _omni_rays(model: DualFisheye | KannalaBrandt) -> tuple[F64, NDArray[np.bool_]]:
    pixels = pixel_grid(model.width, model.height)
    return model.unproject(pixels)


def render_ptz(
    world: World,
    camera: ZoomPinhole,
    q_wg: Quat,
    focal_mm: float,
    *,
    size: tuple[int, int] | None = None,
    centre: F64 | None = None,
) -> Image:
    """The PTZ image at gimbal attitude ``q_wg`` and zoom ``focal_mm``, at ``size`` (default native)."""
    width, height = size or (camera.width, camera.height)
    k = camera.intrinsics(focal_mm, (width, height))
    rays = _pinhole_rays(k.tobytes(), width, height) @ optical_rotation(q_wg).T
    c = np.zeros(3) if centre is None else centre
    return world.sample(c, rays, px_per_rad=float(k[0, 0]))


def render_omni(world: World, model: DualFisheye | KannalaBrandt, r_wo: Mat3, centre: F64) -> Image:
    """The omni image of a camera with optical frame ``r_wo`` at ``centre``; black outside the lens."""
    rays_o, valid = _omni_rays(model)
    fx = model.front.fx if isinstance(model, DualFisheye) else model.fx
    img = world.sample(centre, rays_o @ r_wo.T, px_per_rad=fx)
    img[~valid] = 0
    return img
