"""A simulated view of the inspection plane alone, in one warp: the texture's homography to the view."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import homogeneous
from teleview.common.geometry import Mat3
from teleview.common.images import Image, as_image
from teleview.sim.world import World

F64 = NDArray[np.float64]


def ptz_on_plane(world: World, k: F64, r: Mat3, centre: F64, size: tuple[int, int]) -> Image | None:
    """A view that sees the plane's texture alone: one ``warpPerspective`` of it, whose homography takes
    each output pixel to where its ray meets the plane in the texture (as :meth:`World.sample` finds it,
    pixel by pixel); None when a corner of the view sees past the textured plane."""
    assert world.plane is not None
    width, height = size
    pw = world.level(float(k[0, 0])).shape[1]
    corners = np.array([[0.0, 0.0], [width - 1.0, 0.0], [0.0, height - 1.0], [width - 1.0, height - 1.0]])
    m = r @ np.linalg.inv(k)  # pixel (homogeneous) to world ray
    rays = homogeneous(corners) @ m.T
    tex, _, _, on = world.plane_coords(centre, rays, pw)
    if not on.all():
        return None
    _, mpp = world.plane_source(pw)
    n = np.asarray(world.plane.normal, np.float64)
    e1, e2 = world.plane.axes()
    th, tw = tex.shape[:2]
    depth = world.plane.distance_m - float(n @ centre)
    # tx (n.r) = ((c.e1)(n.r) + depth (e1.r)) / mpp + (tw/2 - 0.5)(n.r), and likewise ty: linear in r.
    row_w = n @ m
    row_x = ((centre @ e1) * row_w + depth * (e1 @ m)) / mpp + (tw / 2 - 0.5) * row_w
    row_y = ((centre @ e2) * row_w + depth * (e2 @ m)) / mpp + (th / 2 - 0.5) * row_w
    h = np.stack([row_x, row_y, row_w])
    out = cv2.warpPerspective(tex, h, (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    return as_image(out)
