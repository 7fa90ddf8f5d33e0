"""The predictive compositor's parts: the view it predicts for, the coarse grid and its cells, the runs of
output pixels the omni fills (merged across strips), the scratch buffers, and the omni maps per grid."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import DualFisheye, KannalaBrandt
from teleview.common.geometry import Mat3, Quat
from teleview.common.images import Image
from teleview.ground.predict import (
    Box,
    InspectionPlane,
    display_rays,
    project_omni,
    ptz_homography,
    rays_in_omni,
)

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
#: The most output pixels (a power of two) one omni sample may stand for, across and down.
MAX_OMNI_STRIDE = 4
#: Runs narrower or shorter than this (output pixels) take the omni at every pixel.
TALL_RUN_PX = 64
OmniModel = DualFisheye | KannalaBrandt
Fractions = tuple[float, float, float]


@dataclass
class CompositeView:
    """One composite's cameras: the PTZ frame, intrinsics, attitudes at capture and display, omni pose."""

    ptz: Image
    size: tuple[int, int]
    k_cap: F64
    k_out: F64
    r_display: Mat3
    r_capture: Mat3
    q_display: Quat
    q_capture: Quat
    extrapolated_s: float
    clamped: bool
    r_wo: Mat3 = field(default_factory=lambda: np.eye(3))
    centre_o: F64 = field(default_factory=lambda: np.zeros(3))

    @property
    def homography(self) -> F64:
        """Captured PTZ pixels to their place at display time."""
        return ptz_homography(self.k_out, self.r_display, self.r_capture, self.k_cap)


@dataclass(frozen=True)
class Coarse:
    """The prediction on the coarse output grid: PTZ weight, omni pixel, validity and lens."""

    grid: F64
    weight: F64
    omni_uv: F64
    omni_ok: NDArray[np.bool_]
    lens: NDArray[np.int8]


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
class Cells:
    """The coarse grid's cells: which need the omni, which of those the PTZ also reaches (the seam band),
    and the PTZ weight at the grid points as 8-bit levels for the blend."""

    need: NDArray[np.bool_]
    band: NDArray[np.bool_]
    weight8: NDArray[np.uint8]

    @property
    def ny(self) -> int:
        return self.weight8.shape[0]

    @property
    def nx(self) -> int:
        return self.weight8.shape[1]

    @staticmethod
    def of(c: Coarse, need_points: NDArray[np.bool_]) -> Cells:
        def any_corner(points: NDArray[np.bool_]) -> NDArray[np.bool_]:
            return np.asarray(points[:-1, :-1] | points[:-1, 1:] | points[1:, :-1] | points[1:, 1:])

        need = any_corner(need_points)
        level = np.rint(c.weight * 255.0).astype(np.uint8)
        return Cells(need, need & any_corner(c.weight > 0.0), level)

    def runs(self, width: int, height: int, strip_cells: int, merge_px: int = 0) -> Iterator[Run]:
        """Per strip of ``strip_cells`` cell rows: each run of columns that needs the omni, as output rows,
        columns and the columns of the seam band within it (None if the PTZ reaches none of it).

        With ``merge_px`` > 0, consecutive strips of one run each whose columns differ by at most that
        many pixels at either end come as one run (see :func:`merge_runs`)."""
        ny, nx = self.need.shape
        xs = _cell_starts(nx, width)
        ys = _cell_starts(ny, height)
        strips = -(-ny // strip_cells)

        def by_strip(cells: NDArray[np.bool_]) -> NDArray[np.bool_]:
            padded = np.zeros((strips * strip_cells, nx), bool)
            padded[:ny] = cells
            return np.asarray(padded.reshape(strips, strip_cells, nx).any(axis=1))

        cols, band_cols = by_strip(self.need), by_strip(self.band)
        # Where each strip's runs of needed columns start and end, all strips at once.
        framed = np.zeros((strips, nx + 2), np.int8)
        framed[:, 1:-1] = cols
        edges = np.diff(framed, axis=1)
        starts, ends = np.nonzero(edges == 1), np.nonzero(edges == -1)[1]
        per_strip: list[list[Run]] = [[] for _ in range(strips)]
        for s, c0, c1 in zip(starts[0].tolist(), starts[1].tolist(), ends.tolist(), strict=True):
            rows = (ys[s * strip_cells], ys[min((s + 1) * strip_cells, ny)])
            hit = np.flatnonzero(band_cols[s, c0:c1])
            band = None if hit.size == 0 else (xs[c0 + int(hit[0])], xs[c0 + int(hit[-1]) + 1])
            per_strip[s].append((rows, (xs[c0], xs[c1]), band))
        if merge_px <= 0:
            return (run for runs in per_strip for run in runs)
        return merge_runs(per_strip, merge_px)


#: One run of output pixels that takes the omni: its rows, its columns, the columns of its seam band.
Run = tuple[tuple[int, int], tuple[int, int], tuple[int, int] | None]


def merge_runs(per_strip: list[list[Run]], slack: int) -> Iterator[Run]:
    """Runs of consecutive strips merged where :func:`_merged` allows, strip by strip: fewer, taller runs
    (each costs a handful of OpenCV calls) for the same pixels."""
    group: Run | None = None
    for runs in per_strip:
        merged = _merged(group, runs[0], slack) if group is not None and len(runs) == 1 else None
        if merged is not None:
            group = merged
            continue
        if group is not None:
            yield group
        group = None
        if len(runs) == 1:
            group = runs[0]
        else:
            yield from runs
    if group is not None:
        yield group


def _merged(a: Run, b: Run, slack: int) -> Run | None:
    """Run ``a`` and the run ``b`` of the strip below it as one, if their ends are ``slack`` px apart or less.

    The columns one of them does not need are cells the PTZ covers alone (the caller merges only where the
    omni sees every grid point): they join the seam band, whose blend gives the PTZ exactly there (weight
    255), as it gives the omni exactly in the cells the PTZ does not reach (weight 0)."""
    (ay0, ay1), (ax0, ax1), a_band = a
    (by0, by1), (bx0, bx1), b_band = b
    x0, x1 = min(ax0, bx0), max(ax1, bx1)
    if ay1 != by0 or max(ax0, bx0) - x0 > slack or x1 - min(ax1, bx1) > slack:
        return None
    spans = [span for span in (a_band, b_band) if span is not None]
    own = max((hi - lo for lo, hi in spans), default=0)
    if ax0 != bx0:
        spans.append((x0, max(ax0, bx0)))
    if ax1 != bx1:
        spans.append((min(ax1, bx1), x1))
    if not spans:
        return (ay0, by1), (x0, x1), None
    band = (min(lo for lo, _ in spans), max(hi for _, hi in spans))
    if band[1] - band[0] > own + 2 * slack:
        return None
    return (ay0, by1), (x0, x1), band


def disjoint(a: Box, b: Box) -> bool:
    """Whether boxes (x0, y0, x1, y1), end exclusive, share no pixel."""
    return a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]


def _cell_starts(cells: int, size: int) -> list[int]:
    """First output pixel of each of ``cells`` grid cells spanning ``size`` pixels, then ``size``."""
    step = (size - 1) / cells
    return [0] + [math.ceil(i * step - 1e-9) for i in range(1, cells)] + [size]


@dataclass(frozen=True)
class Seam:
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
    seam_at: Callable[[int], Seam | None]
    seams: dict[int, Seam | None] = field(default_factory=dict)
    uses: int = 0

    def seam(self, stride: int) -> Seam | None:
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
