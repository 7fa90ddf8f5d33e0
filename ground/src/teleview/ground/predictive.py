"""The ``predictive`` mode: PTZ homography plus a direct fisheye fill, feathered and gain-matched.

The prediction is evaluated on a coarse grid of output pixels (:mod:`teleview.ground.predict`); each
source is then resampled only where it is used: the PTZ over its footprint's box, the omni over
horizontal strips of the grid cells that need it, and the two are blended only where both contribute.
"""

from __future__ import annotations

import functools
from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.grid import cell_box, cell_pixels, grid_points, upsample
from teleview.common.images import Image
from teleview.ground.predict import (
    Box,
    InspectionPlane,
    apply_homography,
    edge_distances,
    mixed_cells,
    visible_edges,
)
from teleview.ground.predictive_parts import (
    F64,
    MAX_OMNI_STRIDE,
    TALL_RUN_PX,
    Buffers,
    Cells,
    Coarse,
    CompositeView,
    Fill,
    Fractions,
    MapBuffers,
    Maps,
    OmniModel,
    Run,
    Seam,
    disjoint,
    omni_map,
)

__all__ = ["MAX_OMNI_STRIDE", "CompositeView", "PredictiveCompositor"]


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
        if not 0 <= gain_alpha <= 1:
            raise ValueError(f"gain_alpha must be in [0, 1], got {gain_alpha}")
        self.plane = plane
        self.grid_step = grid_step
        self.feather_px = feather_px
        self.gain_alpha = gain_alpha
        self.strip_cells = max(1, strip_cells)
        if max_omni_stride not in (1, 2, 4):
            raise ValueError(f"max_omni_stride must be 1, 2 or 4, got {max_omni_stride}")
        self.max_omni_stride = max_omni_stride
        #: Warp the PTZ on a worker thread while the omni fill runs on the caller's.
        self.parallel = parallel
        self._worker: ThreadPoolExecutor | None = None
        self.gain = np.ones(3)
        self._gain_measured = False
        self._gain_frames: tuple[Image, Image] | None = None  # the pair the gain was last measured on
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
        self.gain = np.ones(3)
        self._gain_measured = False
        self._gain_frames = None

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
        uv, ok, lens = omni_map(model, grid, view, self.plane)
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
        warp = self._warp_ptz(view.ptz, g, out, warp_box)
        try:
            if ptz_box is not None:
                self._match_gain(view, omni, c)
            buf = self._buffers(width, height)
            seen = None if seen_all else c.omni_ok.astype(np.float32)
            fill = Fill(omni, c, self._maps(view, model, c), self._gain_matrix(), seen)
            cells = Cells.of(c, need)
            merge_px = 2 * self.grid_step if seen_all else 0
            after_warp: list[Run] = []
            for run in cells.runs(width, height, self.strip_cells, merge_px):
                (y0, y1), (x0, x1), _ = run
                apart = disjoint((x0, y0, x1, y1), warp_box)
                self._omni_run(out if apart else buf.omni, fill, buf, (x0, y0, x1, y1))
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
                self._blend(out, buf, cells, (b0, y0, b1, y1))
        return out, fractions

    def _warp_ptz(self, ptz: Image, g: F64, out: Image, box: Box) -> Future[None] | None:
        """The PTZ warped into ``box`` of ``out``: on the worker thread if there is one (its future), else
        here and now (None)."""
        x0, y0, x1, y1 = box
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        m, dst = shift @ g, out[y0:y1, x0:x1]

        def warp() -> None:
            cv2.warpPerspective(ptz, m, (x1 - x0, y1 - y0), dst=dst)

        if not self.parallel:
            warp()
            return None
        if self._worker is None:  # started by the rendering thread, so it runs at that thread's priority
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ptz-warp")
        return self._worker.submit(warp)

    def _omni_run(self, out: Image, fill: Fill, buf: Buffers, run: Box) -> None:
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
        m1, m2 = self._run_maps(fill.maps, buf.maps[s], c, samples, (width, height))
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

    @staticmethod
    def _run_maps(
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

    def omni_stride(self, c: Coarse, size: tuple[int, int]) -> int:
        """Output pixels between omni samples: the largest power of two up to ``max_omni_stride`` at which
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
        while stride * 2 <= self.max_omni_stride and stride * 2 * density <= 1.0:
            stride *= 2
        return stride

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
        (:meth:`_run_maps`) float maps on the grid's first composite and fixed point after that."""
        if self._maps_kept is None:
            stride = self.omni_stride(c, view.size) if self.max_omni_stride > 1 else 1
            self._maps_kept = Maps(stride, functools.partial(self._seam, view, model, c))
        return self._maps_kept

    def _blend(self, out: Image, buf: Buffers, cells: Cells, box: Box) -> None:
        """Over ``box`` of the seam band: out = (ptz w + omni (255 - w)) / 255, with 8-bit weights, the PTZ
        in ``out`` and the omni in the scratch buffer."""
        width, height = out.shape[1], out.shape[0]
        x0, y0, x1, y1 = box
        w1, w, iw, omni, dst = (b[y0:y1, x0:x1] for b in (buf.w1, buf.w, buf.iw, buf.omni, out))
        sx, sy = (cells.nx - 1) / (width - 1), (cells.ny - 1) / (height - 1)
        m = np.array([[sx, 0.0, x0 * sx], [0.0, sy, y0 * sy]])
        cv2.warpAffine(
            cells.weight8,
            m,
            (x1 - x0, y1 - y0),
            dst=w1,
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        cv2.cvtColor(w1, cv2.COLOR_GRAY2BGR, dst=w)  # one channel resampled, then copied: 40 % cheaper
        cv2.bitwise_not(w, dst=iw)
        cv2.multiply(dst, w, dst=dst, scale=1 / 255)
        cv2.multiply(omni, iw, dst=omni, scale=1 / 255)
        cv2.add(dst, omni, dst=dst)

    def _seam(self, view: CompositeView, model: OmniModel, c: Coarse, stride: int) -> Seam | None:
        """Where the lenses meet inside a grid cell a bilinear map is wrong: map the samples there exactly."""
        cells = mixed_cells(c.lens)
        if not cells.any():
            return None
        pixels = cell_pixels(cells, *view.size)
        corners = pixels[(pixels[:, 0] % stride == 0) & (pixels[:, 1] % stride == 0)]
        uv, _, _ = omni_map(model, corners + (stride - 1) / 2, view, self.plane)  # the blocks' centres
        rows, cols = (corners[:, 1] // stride).astype(np.intp), (corners[:, 0] // stride).astype(np.intp)
        return Seam(rows, cols, uv)

    def _gain_matrix(self) -> NDArray[np.float32] | None:
        """The gain as a diagonal colour matrix for ``cv2.transform`` (3.4 x faster than a per-channel
        lookup table on a 32-row strip, and rounding to nearest as the table did); None if identity."""
        if float(np.max(np.abs(self.gain - 1.0))) * 255 < 0.5:
            return None
        return np.diag(self.gain).astype(np.float32)

    def _match_gain(self, view: CompositeView, omni: Image, c: Coarse) -> None:
        """Per-channel gain so the omni fill matches the PTZ exposure where both see the scene.

        Both sources are sampled at the grid points inside the PTZ footprint that the omni also sees, once
        per new pair of frames: the display runs faster than the cameras, and another composite of the same
        two frames would measure the same exposures.
        """
        if self.gain_alpha <= 0:
            return
        last = self._gain_frames
        if last is not None and last[0] is view.ptz and last[1] is omni:
            return
        both = c.omni_ok & (c.weight >= 1.0)
        if np.count_nonzero(both) < 16:
            return
        src, _ = apply_homography(np.linalg.inv(view.homography), c.grid[both])
        p = _sample(view.ptz, src).sum(axis=0)
        o = _sample(omni, c.omni_uv[both]).sum(axis=0)
        measured = np.clip(p / np.maximum(o, 1.0), 0.5, 2.0)
        alpha = self.gain_alpha if self._gain_measured else 1.0
        self.gain = (1 - alpha) * self.gain + alpha * measured
        self._gain_measured = True
        self._gain_frames = (view.ptz, omni)


def _sample(image: Image, points: F64) -> F64:
    """Bilinear samples (N, 3) of ``image`` at ``points`` (N, 2), as the warps themselves sample."""
    xy = points.astype(np.float32).reshape(1, -1, 2)
    return np.asarray(
        cv2.remap(image, xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), np.float64
    )[0]
