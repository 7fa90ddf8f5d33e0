"""The ``predictive`` mode: the PTZ warped to the display attitude (:mod:`.ptz_warp`), the omni filled
in where the PTZ has not seen (:mod:`.omni_fill`), the two blended over a feathered, gain-matched seam
(:mod:`.seam`).

The prediction is evaluated on a coarse grid of output pixels (:mod:`teleview.ground.predict`); each
source is then resampled only where it is used: the PTZ over its footprint's box, the omni over
horizontal strips of the grid cells that need it, and the two are blended only where both contribute.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from teleview.common.grid import cell_box, grid_points
from teleview.common.images import Image
from teleview.ground.compositor.cells import Cells, Run, disjoint
from teleview.ground.compositor.omni_fill import (
    MAX_OMNI_STRIDE,
    Buffers,
    Fill,
    Maps,
    lens_seam,
    omni_map,
    omni_run,
    omni_stride,
)
from teleview.ground.compositor.ptz_warp import PtzWarp
from teleview.ground.compositor.seam import ExposureGain, blend
from teleview.ground.compositor.view import F64, Coarse, CompositeView, Fractions, OmniModel
from teleview.ground.predict import InspectionPlane, apply_homography, edge_distances, visible_edges


class PredictiveCompositor:
    """Renders the ``predictive`` mode; keeps the omni-to-PTZ gain estimate between composites."""

    def __init__(
        self,
        *,
        plane: InspectionPlane,
        grid_step: int = 16,
        feather_px: float = 24.0,
        gain_alpha: float = 0.3,
        strip_cells: int = 2,
        max_omni_stride: int = MAX_OMNI_STRIDE,
        parallel: bool = True,
    ) -> None:
        if grid_step < 2:
            raise ValueError(f"grid_step must be >= 2, got {grid_step}")
        if not feather_px > 0:
            raise ValueError(f"feather_px must be positive, got {feather_px}")
        self.plane = plane
        self.grid_step = grid_step
        self.feather_px = feather_px
        self.strip_cells = max(1, strip_cells)
        if max_omni_stride not in (1, 2, 4):
            raise ValueError(f"max_omni_stride must be 1, 2 or 4, got {max_omni_stride}")
        self.max_omni_stride = max_omni_stride
        #: Warp the PTZ on a worker thread while the omni fill runs on the caller's.
        self.ptz_warp = PtzWarp(parallel=parallel)
        self.exposure = ExposureGain(gain_alpha)
        self._buf: dict[tuple[int, int], Buffers] = {}
        self._coarse_key: tuple[object, ...] | None = None
        self._coarse_last: Coarse | None = None
        self._maps_kept: Maps | None = None
        self._grid: dict[tuple[int, int], F64] = {}

    @property
    def last_coarse(self) -> Coarse | None:
        """The grid behind the last composite: its PTZ weights and where the omni sees."""
        return self._coarse_last

    def reset(self) -> None:
        """Forget the gain estimate (a new scene or camera)."""
        self.exposure.reset()

    def measure_gain(self, view: CompositeView, omni: Image, model: OmniModel) -> bool:
        """The exposure gain of a pair of pictures measured without composing them (when only the pages
        compose, the ground still tells them the gain): over ``view``'s grid, as :meth:`render` would.
        Whether it measured."""
        c = self.coarse(view, model)
        if bool((c.weight > 0.0).any()):
            self.exposure.match(view, omni, c)
        return self.exposure.measured_on(view.ptz, omni)

    def coarse(self, view: CompositeView, model: OmniModel | None) -> Coarse:
        """PTZ feather weights and the omni map on the coarse grid of output pixels."""
        width, height = view.size
        grid = self._grid.get(view.size)
        if grid is None:
            grid = self._grid[view.size] = grid_points(width, height, self.grid_step)
        capture = (view.ptz.shape[1], view.ptz.shape[0])
        g = view.homography
        src, front = apply_homography(np.linalg.inv(g), grid)
        edges = edge_distances(src, *capture)
        ptz_in = front & (edges.min(axis=0) > 0)
        # Feather only along frame edges that show in the output, over feather_px output pixels
        # (captured pixels scaled by the zoom ratio).
        seen = visible_edges(g, capture, view.size)
        if seen.any():
            dist = edges[seen].min(axis=0) * (view.k_out[0, 0] / view.k_cap[0, 0])
            weight = np.where(ptz_in, np.clip(dist / self.feather_px, 0.0, 1.0), 0.0)
        else:
            weight = ptz_in.astype(np.float64)
        shape = weight.shape
        if model is None:
            return Coarse(
                grid,
                ptz_in.astype(np.float64),
                np.zeros(grid.shape),
                np.zeros(shape, bool),
                np.zeros(shape, np.int8),
            )
        uv, ok, lens = omni_map(model, grid, view, view.plane or self.plane)
        # Where the omni has nothing, the PTZ is used at full weight right up to its edge.
        return Coarse(grid, np.where(ok, weight, ptz_in.astype(np.float64)), uv, ok, lens)

    def render(
        self, view: CompositeView, omni: Image | None, model: OmniModel | None
    ) -> tuple[Image, Fractions]:
        """The composite and the fractions of it from the PTZ, from the omni, and empty.

        The PTZ is warped straight into the output — on a worker thread, while this one fills the omni
        (OpenCV releases the GIL, and the fill's many small calls leave a core free that the warp uses);
        the omni is remapped over the runs of grid cells that need it, through maps kept per grid (fixed
        point once a grid is reused) — or, where one omni pixel spans several output pixels, remapped at
        every ``stride``-th pixel once and upsampled — straight into the output where the warp does not
        write, into a scratch buffer where it does; once the warp is done, the two are blended over the
        seam band with 8-bit weights and the rest of the scratch is copied in.
        """
        width, height = view.size
        c = self._coarse_cached(view, model if omni is not None else None)
        points = c.weight.size
        fractions = (
            float(np.count_nonzero(c.weight >= 0.5) / points),
            float(np.count_nonzero(c.omni_ok & (c.weight < 0.5)) / points),
            float(np.count_nonzero(~c.omni_ok & (c.weight <= 0.0)) / points),
        )
        out = np.empty((height, width, 3), np.uint8)
        need = c.omni_ok & (c.weight < 1.0)
        g = view.homography
        if omni is None or model is None or not need.any():
            cv2.warpPerspective(view.ptz, g, (width, height), dst=out)  # black beyond the PTZ frame
            return out, fractions
        ptz_box = cell_box(c.weight > 0.0, width, height)
        seen_all = bool(c.omni_ok.all())
        # Every cell outside the PTZ's box takes the omni: warp the box only, straight into the output.
        warp_box = ptz_box if ptz_box is not None and seen_all else (0, 0, width, height)
        warp = self.ptz_warp.warp(view.ptz, g, out, warp_box)
        try:
            if ptz_box is not None:
                self.exposure.match(view, omni, c)
            buf = self._buffers(width, height)
            seen = None if seen_all else c.omni_ok.astype(np.float32)
            fill = Fill(omni, c, self._maps(view, model, c), self.exposure.matrix(), seen)
            cells = Cells.of(c, need)
            merge_px = 2 * self.grid_step if seen_all else 0
            after_warp: list[Run] = []
            for run in cells.runs(width, height, self.strip_cells, merge_px):
                (y0, y1), (x0, x1), _ = run
                apart = disjoint((x0, y0, x1, y1), warp_box)
                omni_run(out if apart else buf.omni, fill, buf, (x0, y0, x1, y1))
                if not apart:
                    after_warp.append(run)
            fill.maps.uses += 1
        finally:
            if warp is not None:
                warp.result()
        for (y0, y1), (x0, x1), band in after_warp:
            b0, b1 = band if band is not None else (x1, x1)
            for lo, hi in ((x0, b0), (b1, x1)):  # the omni alone, either side of the band
                if hi > lo:
                    np.copyto(out[y0:y1, lo:hi], buf.omni[y0:y1, lo:hi])
            if band is not None:
                blend(out, buf, cells, (b0, y0, b1, y1))
        return out, fractions

    def _coarse_cached(self, view: CompositeView, model: OmniModel | None) -> Coarse:
        """:meth:`coarse`, reused while the geometry it depends on is the same (a still gimbal)."""
        key = (
            view.size,
            view.ptz.shape,
            model,
            view.k_out.tobytes(),
            view.k_cap.tobytes(),
            view.r_display.tobytes(),
            view.r_capture.tobytes(),
            view.r_wo.tobytes(),
            view.centre_o.tobytes(),
            view.centre_capture.tobytes(),
            view.plane,
        )
        if self._coarse_key != key or self._coarse_last is None:
            self._coarse_last = self.coarse(view, model)
            self._coarse_key = key
            self._maps_kept = None
        return self._coarse_last

    def _buffers(self, width: int, height: int) -> Buffers:
        buf = self._buf.get((width, height))
        if buf is None:
            self._buf.clear()
            buf = Buffers.new(width, height)
            self._buf[(width, height)] = buf
            self._maps_kept = None
        return buf

    def _maps(self, view: CompositeView, model: OmniModel, c: Coarse) -> Maps:
        """The omni maps of this grid: their sampling stride and exact seam entries, then per run
        (:func:`.omni_fill.run_maps`) float maps on the grid's first composite and fixed point after that."""
        if self._maps_kept is None:
            stride = omni_stride(c, view.size, self.max_omni_stride) if self.max_omni_stride > 1 else 1
            self._maps_kept = Maps(
                stride, functools.partial(lens_seam, view, model, c, view.plane or self.plane)
            )
        return self._maps_kept
