"""The ``predictive`` mode: PTZ homography plus a direct fisheye fill, feathered and gain-matched.

The prediction is evaluated on a coarse grid of output pixels (:mod:`teleview.ground.predict`); each
source is then resampled only where it is used: the PTZ over its footprint's box, the omni over
horizontal strips of the grid cells that need it, and the two are blended only where both contribute.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import DualFisheye, KannalaBrandt
from teleview.common.geometry import Mat3, Quat
from teleview.common.grid import cell_box, cell_pixels, grid_points, upsample
from teleview.common.images import Image, as_image
from teleview.ground.predict import (
    Box,
    InspectionPlane,
    apply_homography,
    box_intersection,
    display_rays,
    edge_distances,
    mixed_cells,
    project_omni,
    ptz_homography,
    rays_in_omni,
    visible_edges,
)

F64 = NDArray[np.float64]
OmniModel = DualFisheye | KannalaBrandt
Fractions = tuple[float, float, float]


@dataclass
class View:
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
class _Seam:
    """Output pixels where the two fisheye lenses meet, with their exact omni coordinates."""

    pixels: F64
    uv: F64


def omni_map(
    model: OmniModel, pixels: F64, view: View, plane: InspectionPlane
) -> tuple[F64, NDArray[np.bool_], NDArray[np.int8]]:
    """Omni pixel, validity and lens for output ``pixels`` of the predicted view."""
    rays_w = display_rays(view.k_out, view.r_display, pixels)
    rays_o = rays_in_omni(rays_w, centre_p=np.zeros(3), centre_o=view.centre_o, r_wo=view.r_wo, plane=plane)
    return project_omni(model, rays_o)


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
        self.gain = np.ones(3)
        self._gain_measured = False

    def reset(self) -> None:
        """Forget the gain estimate (a new scene or camera)."""
        self.gain = np.ones(3)
        self._gain_measured = False

    def coarse(self, view: View, model: OmniModel | None) -> Coarse:
        """PTZ feather weights and the omni map on the coarse grid of output pixels."""
        width, height = view.size
        grid = grid_points(width, height, self.grid_step)
        capture = (view.ptz.shape[1], view.ptz.shape[0])
        src, front = apply_homography(np.linalg.inv(view.homography), grid)
        edges = edge_distances(src, *capture)
        ptz_in = front & (edges.min(axis=0) > 0)
        # Feather only along frame edges that show in the output, over feather_px output pixels
        # (captured pixels scaled by the zoom ratio).
        seen = visible_edges(view.homography, capture, view.size)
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

    def render(self, view: View, omni: Image | None, model: OmniModel | None) -> tuple[Image, Fractions]:
        """The composite and the fractions of it from the PTZ, from the omni, and empty."""
        width, height = view.size
        c = self.coarse(view, model if omni is not None else None)
        fractions = (
            float(np.mean(c.weight >= 0.5)),
            float(np.mean(c.omni_ok & (c.weight < 0.5))),
            float(np.mean(~c.omni_ok & (c.weight <= 0.0))),
        )
        out = np.zeros((height, width, 3), np.uint8)
        ptz_box = cell_box(c.weight > 0.0, width, height)
        if ptz_box is not None:
            x0, y0, x1, y1 = ptz_box
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            cv2.warpPerspective(view.ptz, shift @ view.homography, (x1 - x0, y1 - y0), dst=out[y0:y1, x0:x1])
        need = c.omni_ok & (c.weight < 1.0)
        if omni is None or model is None or not need.any():
            return out, fractions
        if ptz_box is not None:
            self._match_gain(view, omni, c)
        lut = self._gain_lut()
        seam = self._seam(view, model, c)
        for strip, rows in self._strips(height, c.grid.shape[0]):
            box = cell_box(_only_rows(need, rows), width, height)
            if box is None:
                continue
            box = (box[0], max(box[1], strip[0]), box[2], min(box[3], strip[1]))
            if box[1] >= box[3]:
                continue
            filled = self._fill(view, omni, c, box, seam)
            if lut is not None:
                cv2.LUT(filled, lut, dst=filled)
            self._place(out, filled, box, c, _only_rows(c.weight > 0.0, rows))
        return out, fractions

    def _strips(self, height: int, ny: int) -> list[tuple[tuple[int, int], slice]]:
        """Output row ranges of ``strip_cells`` grid-cell rows each, with the grid rows that affect them."""
        sy = (height - 1) / (ny - 1)
        strips = []
        for j0 in range(0, ny - 1, self.strip_cells):
            j1 = min(j0 + self.strip_cells, ny - 1)
            y0 = round(j0 * sy)
            y1 = height if j1 == ny - 1 else round(j1 * sy)
            strips.append(((y0, y1), slice(max(j0 - 1, 0), min(j1 + 2, ny))))
        return strips

    def _place(self, out: Image, filled: Image, box: Box, c: Coarse, ptz_rows: NDArray[np.bool_]) -> None:
        """Write the fill into ``out``: blended where the PTZ may contribute, copied elsewhere."""
        width, height = out.shape[1], out.shape[0]
        x0, y0, x1, y1 = box
        ptz_cols = cell_box(ptz_rows, width, height)
        both = None if ptz_cols is None else box_intersection(box, (ptz_cols[0], y0, ptz_cols[2], y1))
        if both is None:
            out[y0:y1, x0:x1] = filled
            return
        bx0, _, bx1, _ = both
        if bx0 > x0:
            out[y0:y1, x0:bx0] = filled[:, : bx0 - x0]
        if bx1 < x1:
            out[y0:y1, bx1:x1] = filled[:, bx1 - x0 :]
        view = out[y0:y1, bx0:bx1]
        w = upsample(c.weight, width, height, both)
        cv2.blendLinear(view, filled[:, bx0 - x0 : bx1 - x0], w, 1.0 - w, dst=view)

    def _seam(self, view: View, model: OmniModel, c: Coarse) -> _Seam | None:
        """Where the lenses meet inside a grid cell a bilinear map is wrong: map those pixels exactly."""
        cells = mixed_cells(c.lens)
        if not cells.any():
            return None
        pixels = cell_pixels(cells, *view.size)
        uv, _, _ = omni_map(model, pixels, view, self.plane)
        return _Seam(pixels, uv)

    def _fill(self, view: View, omni: Image, c: Coarse, box: Box, seam: _Seam | None) -> Image:
        """The omni image remapped into output ``box``, black where it sees nothing."""
        width, height = view.size
        x0, y0, x1, y1 = box
        map_x = upsample(c.omni_uv[..., 0], width, height, box)
        map_y = upsample(c.omni_uv[..., 1], width, height, box)
        if seam is not None:
            px = seam.pixels
            keep = (px[:, 0] >= x0) & (px[:, 0] < x1) & (px[:, 1] >= y0) & (px[:, 1] < y1)
            rows, cols = px[keep, 1].astype(np.intp) - y0, px[keep, 0].astype(np.intp) - x0
            map_x[rows, cols] = seam.uv[keep, 0]
            map_y[rows, cols] = seam.uv[keep, 1]
        filled = as_image(cv2.remap(omni, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT))
        if not c.omni_ok.all():
            valid = upsample(c.omni_ok.astype(np.float32), width, height, box) > 0.5
            filled = as_image(cv2.bitwise_and(filled, filled, mask=valid.astype(np.uint8)))
        return filled

    def _gain_lut(self) -> Image | None:
        """Per-channel lookup table applying the gain (faster than a multiply on uint8); None if identity."""
        if float(np.max(np.abs(self.gain - 1.0))) * 255 < 0.5:
            return None
        levels = np.arange(256, dtype=np.float64)[:, None] * self.gain[None, :]
        return np.clip(levels + 0.5, 0, 255).astype(np.uint8).reshape(1, 256, 3)

    def _match_gain(self, view: View, omni: Image, c: Coarse) -> None:
        """Per-channel gain so the omni fill matches the PTZ exposure where both see the scene.

        Both sources are sampled at the grid points inside the PTZ footprint that the omni also sees.
        """
        if self.gain_alpha <= 0:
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


def _only_rows(mask: NDArray[np.bool_], rows: slice) -> NDArray[np.bool_]:
    """``mask`` with every grid row outside ``rows`` cleared."""
    out = np.zeros_like(mask)
    out[rows] = mask[rows]
    return out


def _sample(image: Image, points: F64) -> F64:
    """Bilinear samples (N, 3) of ``image`` at ``points`` (N, 2), as the warps themselves sample."""
    xy = points.astype(np.float32).reshape(1, -1, 2)
    return np.asarray(
        cv2.remap(image, xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), np.float64
    )[0]
