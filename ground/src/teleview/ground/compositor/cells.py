"""The coarse grid's cells the omni fills: which need it, which the PTZ also reaches (the seam band), and
the runs of output pixels they make, strip by strip, merged where the blend keeps every pixel."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from teleview.ground.compositor.view import Coarse
from teleview.ground.predict import Box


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
