"""The omni fill: the omni camera remapped into the composite where the PTZ has not seen, over runs of
output pixels, through maps kept per grid (float on a grid's first composite, fixed point after), at one
sample per ``stride`` x ``stride`` block where the omni's resolution allows, with the exact samples where
the two fisheye lenses meet."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.grid import cell_pixels, upsample
from teleview.common.images import Image
from teleview.ground.compositor.view import F32, F64, Coarse, CompositeView, OmniModel
from teleview.ground.predict import (
    Box,
    InspectionPlane,
    display_rays,
    mixed_cells,
    project_omni,
    rays_in_omni,
)

#: The most output pixels (a power of two) one omni sample may stand for, across and down.
MAX_OMNI_STRIDE = 4
#: Runs narrower or shorter than this (output pixels) take the omni at every pixel.
TALL_RUN_PX = 64


@dataclass(frozen=True)
class MapBuffers:
    """The omni maps at one sampling stride, float and fixed point, for every block of the output."""

    stride: int
    map_x: NDArray[np.float32]
    map_y: NDArray[np.float32]
    fixed_xy: NDArray[np.int16]
    fixed_a: NDArray[np.uint16]

    @staticmethod
    def new(width: int, height: int, stride: int) -> MapBuffers:
        rows, cols = -(-height // stride), -(-width // stride)
        return MapBuffers(
            stride=stride,
            map_x=np.empty((rows, cols), np.float32),
            map_y=np.empty((rows, cols), np.float32),
            fixed_xy=np.empty((rows, cols, 2), np.int16),
            fixed_a=np.empty((rows, cols), np.uint16),
        )


@dataclass(frozen=True)
class Buffers:
    """Per output size, reused by every composite: the omni maps per stride, the omni samples and their
    upsampling, the omni where the PTZ warp also writes, and the seam band's weights. Only the parts a
    composite needs are written."""

    maps: dict[int, MapBuffers]
    omni: Image
    low: Image
    up: Image
    w1: NDArray[np.uint8]
    w: Image
    iw: Image

    @staticmethod
    def new(width: int, height: int) -> Buffers:
        def rgb() -> Image:
            return np.empty((height, width, 3), np.uint8)

        return Buffers(
            maps={s: MapBuffers.new(width, height, s) for s in (1, 2, 4)},
            omni=rgb(),
            low=rgb(),
            up=np.empty((height + MAX_OMNI_STRIDE, width + MAX_OMNI_STRIDE, 3), np.uint8),
            w1=np.empty((height, width), np.uint8),
            w=rgb(),
            iw=rgb(),
        )


@dataclass(frozen=True)
class LensSeam:
    """Map entries (rows, columns) where the two fisheye lenses meet, with their exact omni coordinates."""

    rows: NDArray[np.intp]
    cols: NDArray[np.intp]
    uv: F64


@dataclass(frozen=True)
class Fill:
    """What one composite fills from the omni: its frame, the grid, the grid's maps, the gain matrix."""

    omni: Image
    coarse: Coarse
    maps: Maps
    gain: F32 | None
    #: Where the omni sees each grid point, as 0/1 for upsampling; None where it sees them all.
    seen: F32 | None


@dataclass
class Maps:
    """How one grid's omni maps are sampled (map entry (j, i) stands for the ``stride`` x ``stride`` block
    of output pixels from ``stride * (i, j)``; runs too short for that take stride 1), the exact entries
    along the lenses' seam per stride (made on first use), and how many composites used the grid so far."""

    stride: int
    seam_at: Callable[[int], LensSeam | None]
    seams: dict[int, LensSeam | None] = field(default_factory=dict)
    uses: int = 0

    def seam(self, stride: int) -> LensSeam | None:
        if stride not in self.seams:
            self.seams[stride] = self.seam_at(stride)
        return self.seams[stride]


def omni_map(
    model: OmniModel, pixels: F64, view: CompositeView, plane: InspectionPlane
) -> tuple[F64, NDArray[np.bool_], NDArray[np.int8]]:
    """Omni pixel, validity and lens for output ``pixels`` of the predicted view."""
    rays_w = display_rays(view.k_out, view.r_display, pixels)
    rays_o = rays_in_omni(rays_w, centre_p=np.zeros(3), centre_o=view.centre_o, r_wo=view.r_wo, plane=plane)
    return project_omni(model, rays_o)


def lens_seam(
    view: CompositeView, model: OmniModel, c: Coarse, plane: InspectionPlane, stride: int
) -> LensSeam | None:
    """Where the lenses meet inside a grid cell a bilinear map is wrong: map the samples there exactly."""
    cells = mixed_cells(c.lens)
    if not cells.any():
        return None
    pixels = cell_pixels(cells, *view.size)
    corners = pixels[(pixels[:, 0] % stride == 0) & (pixels[:, 1] % stride == 0)]
    uv, _, _ = omni_map(model, corners + (stride - 1) / 2, view, plane)  # the blocks' centres
    rows, cols = (corners[:, 1] // stride).astype(np.intp), (corners[:, 0] // stride).astype(np.intp)
    return LensSeam(rows, cols, uv)


def omni_stride(c: Coarse, size: tuple[int, int], most: int) -> int:
    """Output pixels between omni samples: the largest power of two up to ``most`` at which
    no two neighbouring samples are more than one omni pixel apart (the omni's own resolution, which
    bicubic upsampling of the samples then reproduces within 0.05 dB: ``teleview eval prediction``)."""
    width, height = size
    ny, nx = c.lens.shape
    density = 0.0
    for (a, b), step in (
        ((np.s_[:, 1:], np.s_[:, :-1]), (width - 1) / (nx - 1)),
        ((np.s_[1:], np.s_[:-1]), (height - 1) / (ny - 1)),
    ):
        same = c.omni_ok[a] & c.omni_ok[b] & (c.lens[a] == c.lens[b])
        if same.any():
            moved = c.omni_uv[a] - c.omni_uv[b]
            density = max(density, float(np.hypot(moved[..., 0], moved[..., 1])[same].max()) / step)
    stride = 1
    while stride * 2 <= most and stride * 2 * density <= 1.0:
        stride *= 2
    return stride


def omni_run(out: Image, fill: Fill, buf: Buffers, run: Box) -> None:
    """The omni into one run of ``out`` (the output or the scratch of its size): remapped at its
    samples, gain-matched, blacked out where the omni sees nothing. At stride s > 1 a sample stands
    for an s x s block of pixels: the run's blocks, with one more around them, are upsampled
    bicubically (``cv2.resize``) and cropped."""
    x0, y0, x1, y1 = run
    c, s = fill.coarse, fill.maps.stride
    height, width = out.shape[:2]
    if min(x1 - x0, y1 - y0) < TALL_RUN_PX:
        s = 1  # a short run: the upsampling's fixed cost would outweigh the samples it saves
    if s == 1:
        samples, dst = run, out[y0:y1, x0:x1]
    else:
        blocks_x, blocks_y = -(-width // s), -(-height // s)
        i0, j0 = max(x0 // s - 1, 0), max(y0 // s - 1, 0)
        samples = (i0, j0, min(-(-x1 // s) + 1, blocks_x), min(-(-y1 // s) + 1, blocks_y))
        dst = buf.low[j0 : samples[3], i0 : samples[2]]
    m1, m2 = run_maps(fill.maps, buf.maps[s], c, samples, (width, height))
    cv2.remap(fill.omni, m1, m2, cv2.INTER_LINEAR, dst=dst)
    if fill.gain is not None:
        cv2.transform(dst, fill.gain, dst=dst)
    if fill.seen is not None:
        i0, j0, i1, j1 = samples
        seen = upsample(fill.seen, width, height, (s * i0, s * j0, s * i1, s * j1), stride=s)
        cv2.bitwise_and(dst, dst, dst=dst, mask=(seen > 0.5).astype(np.uint8))
    if s > 1:
        up = buf.up[: s * dst.shape[0], : s * dst.shape[1]]
        cv2.resize(dst, (up.shape[1], up.shape[0]), dst=up, interpolation=cv2.INTER_CUBIC)
        ox, oy = s * samples[0], s * samples[1]
        np.copyto(out[y0:y1, x0:x1], up[y0 - oy : y1 - oy, x0 - ox : x1 - ox])


def run_maps(
    maps: Maps, buf: MapBuffers, c: Coarse, samples: Box, size: tuple[int, int]
) -> tuple[NDArray[np.float32], NDArray[np.float32]] | tuple[NDArray[np.int16], NDArray[np.uint16]]:
    """The omni maps at one run's samples (i0, j0, i1, j1; blocks of ``s`` pixels): upsampled from
    the grid on the grid's first composite; converted to fixed point on its second, reused after that."""
    i0, j0, i1, j1 = samples
    mx, my = buf.map_x[j0:j1, i0:i1], buf.map_y[j0:j1, i0:i1]
    if maps.uses == 0:
        s = buf.stride
        box = (s * i0, s * j0, s * i1, s * j1)
        upsample(c.omni_uv[..., 0], *size, box, out=mx, stride=s)
        upsample(c.omni_uv[..., 1], *size, box, out=my, stride=s)
        seam = maps.seam(s)
        if seam is not None:
            at = (seam.rows >= j0) & (seam.rows < j1) & (seam.cols >= i0) & (seam.cols < i1)
            mx[seam.rows[at] - j0, seam.cols[at] - i0] = seam.uv[at, 0]
            my[seam.rows[at] - j0, seam.cols[at] - i0] = seam.uv[at, 1]
        return mx, my
    fixed_xy, fixed_a = buf.fixed_xy[j0:j1, i0:i1], buf.fixed_a[j0:j1, i0:i1]
    if maps.uses == 1:
        cv2.convertMaps(mx, my, cv2.CV_16SC2, dstmap1=fixed_xy, dstmap2=fixed_a)
    return fixed_xy, fixed_a
