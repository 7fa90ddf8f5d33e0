"""The simulated servo cell's stereo pair: two rectified pinhole cameras (6 mm lens, 3.75 µm pixels, as
the seed's Fig. 3.9) looking at a textured planar target, for testing the stereo and pose code."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

FOCAL_PX = 6.0e-3 / 3.75e-6  # 1600 px


def texture(size: int = 1024, seed: int = 5) -> NDArray[np.uint8]:
    """A deterministic random-dot texture with structure at several scales (block matching needs it)."""
    rng = np.random.default_rng(seed)
    out = np.zeros((size, size), np.float32)
    for cells in (8, 32, 128, 512):
        layer = rng.uniform(0, 1, (cells, cells)).astype(np.float32)
        out += cv2.resize(layer, (size, size), interpolation=cv2.INTER_CUBIC)
    out -= out.min()
    return np.asarray(np.clip(out / out.max() * 255, 0, 255), np.uint8)


def render_pair(
    tex: NDArray[np.uint8],
    *,
    depth_m: float,
    baseline_m: float,
    size: tuple[int, int] = (640, 480),
    focal_px: float = FOCAL_PX,
    texel_m: float = 0.0002,
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Left and right images of a fronto-parallel textured plane ``depth_m`` ahead; the right camera sits
    ``baseline_m`` to the left camera's right, rows aligned (a rectified pair)."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    cx, cy = (w - 1) / 2, (h - 1) / 2
    images = []
    for offset in (0.0, baseline_m):
        x = (u - cx) * depth_m / focal_px + offset  # the plane point each pixel sees, metres
        y = (v - cy) * depth_m / focal_px
        map_x = (x / texel_m + tex.shape[1] / 2).astype(np.float32)
        map_y = (y / texel_m + tex.shape[0] / 2).astype(np.float32)
        images.append(
            np.asarray(
                cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT), np.uint8
            )
        )
    return images[0], images[1]
