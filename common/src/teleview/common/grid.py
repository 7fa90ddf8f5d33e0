"""A coarse grid of output pixels: evaluate a smooth per-pixel mapping every ``step`` pixels, then upsample.

Grid corners land exactly on the image's corner pixels, so bilinear upsampling of an affine function is
exact; cells where the mapping is not smooth are found and their pixels computed one by one.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]


def grid_points(width: int, height: int, step: int) -> F64:
    """Output pixels on an evenly spaced grid that includes all four corners (spacing about ``step``)."""
    nx = max(2, math.ceil((width - 1) / step) + 1)
    ny = max(2, math.ceil((height - 1) / step) + 1)
    gx, gy = np.meshgrid(np.linspace(0, width - 1, nx), np.linspace(0, height - 1, ny))
    return np.stack([gx, gy], axis=-1)


def upsample(
    coarse: F32 | F64,
    width: int,
    height: int,
    box: tuple[int, int, int, int] | None = None,
    *,
    out: F32 | None = None,
    stride: int = 1,
) -> F32:
    """Bilinear upsampling of one channel on a :func:`grid_points` grid to the output pixels in ``box``.

    ``box`` is (x0, y0, x1, y1), end exclusive, of a ``width`` x ``height`` output (default: all of it);
    grid corners land exactly on the output's corner pixels. With ``stride`` s, one value per s x s block
    of the box is evaluated, at the block's centre (x0 + s i + (s - 1) / 2, the pixel centres
    ``cv2.resize`` by s puts a source pixel at): the box's sides must then be multiples of s (it may reach
    past the output; the grid's edge values continue there). ``out`` (float32, the result's size, a view
    of a larger array if need be) receives the result instead of a new array.
    """
    ny, nx = coarse.shape[:2]
    x0, y0, x1, y1 = box or (0, 0, width, height)
    if stride < 1 or (x1 - x0) % stride or (y1 - y0) % stride:
        raise ValueError(f"box {(x0, y0, x1, y1)} is not a whole number of strides of {stride}")
    shape = ((y1 - y0) // stride, (x1 - x0) // stride)
    sx, sy = (nx - 1) / (width - 1), (ny - 1) / (height - 1)
    centre = (stride - 1) / 2
    m = np.array([[sx * stride, 0.0, (x0 + centre) * sx], [0.0, sy * stride, (y0 + centre) * sy]])
    if out is not None and (out.shape != shape or out.dtype != np.float32):
        raise ValueError(f"out must be float32 of shape {shape}, got {out.dtype} {out.shape}")
    # One channel at a time: OpenCV's single-channel float path is many times faster than its 2-channel one.
    return np.asarray(
        cv2.warpAffine(
            np.ascontiguousarray(coarse, dtype=np.float32),
            m,
            (shape[1], shape[0]),
            dst=out,
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
    )


def cell_box(points: NDArray[np.bool_], width: int, height: int) -> tuple[int, int, int, int] | None:
    """Output pixel box (x0, y0, x1, y1), end exclusive, of the grid cells touching any marked grid point."""
    rows = np.flatnonzero(points.any(axis=1))
    cols = np.flatnonzero(points.any(axis=0))
    if rows.size == 0:
        return None
    ny, nx = points.shape
    sx, sy = (width - 1) / (nx - 1), (height - 1) / (ny - 1)
    x0 = math.floor(max(cols[0] - 1, 0) * sx)
    x1 = math.ceil(min(cols[-1] + 1, nx - 1) * sx) + 1
    y0 = math.floor(max(rows[0] - 1, 0) * sy)
    y1 = math.ceil(min(rows[-1] + 1, ny - 1) * sy) + 1
    return x0, y0, min(x1, width), min(y1, height)


def cell_pixels(cells: NDArray[np.bool_], width: int, height: int) -> F64:
    """The output pixels (x, y) inside the marked grid cells."""
    ny, nx = cells.shape[0] + 1, cells.shape[1] + 1
    col = np.minimum((np.arange(width) * (nx - 1) / (width - 1)).astype(np.int64), nx - 2)
    row = np.minimum((np.arange(height) * (ny - 1) / (height - 1)).astype(np.int64), ny - 2)
    rows_hit = np.flatnonzero(np.asarray(cells.any(axis=1))[row])
    inside = cells[row[rows_hit][:, None], col[None, :]]
    ys, xs = np.nonzero(inside)
    return np.stack([xs.astype(np.float64), rows_hit[ys].astype(np.float64)], axis=-1)
