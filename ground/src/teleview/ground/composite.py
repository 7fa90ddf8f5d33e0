"""The compositor: the predicted PTZ view at display time, filled from the omni camera (DESIGN §4).

Modes:
  ``predictive`` PTZ homography + direct fisheye remap on a coarse grid, feathered seam, gain match.
  ``paper``      the seed's steps 5-8 literally (:mod:`teleview.ground.paper`).
  ``warp-only``  the PTZ frame warped to the display attitude, black elsewhere (single-camera "timewarp").
  ``delayed``    the PTZ frame as it arrived, scaled to the output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import DualFisheye, KannalaBrandt
from teleview.common.geometry import (
    IDENTITY_QUAT,
    Mat3,
    Quat,
    optical_rotation,
    quat_to_matrix,
    rotation_angle,
)
from teleview.common.images import Image, as_image
from teleview.common.rig import RigConfig
from teleview.ground.history import AttitudeHistory
from teleview.ground.paper import PaperBaseline, plane_homography
from teleview.ground.predict import (
    InspectionPlane,
    apply_homography,
    border_distance,
    cell_box,
    cell_pixels,
    display_rays,
    edge_distances,
    grid_points,
    mixed_cells,
    project_omni,
    ptz_homography,
    rays_in_omni,
    upsample,
    visible_edges,
)

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
MODES = ("predictive", "paper", "warp-only", "delayed")


class FrameError(ValueError):
    """A frame the compositor cannot use (wrong shape, dtype, or missing zoom)."""


@dataclass(frozen=True)
class Frame:
    """A decoded camera frame: BGR pixels, capture time (ground clock, ns), zoom at capture (PTZ only)."""

    image: Image
    capture_ns: int
    focal_mm: float | None = None


@dataclass(frozen=True)
class CompositeMeta:
    """What a composite shows: content ages, the rotation it predicts over, and where its pixels came from."""

    mode: str
    display_ns: int
    ptz_capture_ns: int
    omni_capture_ns: int | None
    content_age_s: float
    omni_age_s: float | None
    rotation_deg: float
    ptz_fraction: float
    omni_fraction: float
    empty_fraction: float
    extrapolated_s: float
    extrapolation_clamped: bool
    gain: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Composite:
    image: Image
    meta: CompositeMeta


@dataclass
class _Job:
    """Everything one composite needs: the PTZ frame, intrinsics, attitudes, the homography, the omni pose."""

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
        return ptz_homography(self.k_out, self.r_display, self.r_capture, self.k_cap)


@dataclass(frozen=True)
class _Coarse:
    """The prediction on the coarse output grid: PTZ weight, omni pixel, omni validity, omni lens."""

    grid: F64
    weight: F64
    omni_uv: F64
    omni_ok: NDArray[np.bool_]
    lens: NDArray[np.int8]


def _check_image(name: str, image: object, width: int, height: int) -> Image:
    """``image`` as an HxWx3 uint8 array with the camera's aspect ratio, or a :class:`FrameError`."""
    if not isinstance(image, np.ndarray):
        raise FrameError(f"{name} frame: expected a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise FrameError(f"{name} frame: expected dtype uint8, got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 2 or image.shape[1] < 2:
        raise FrameError(f"{name} frame: expected shape (H, W, 3), got {image.shape}")
    h, w = image.shape[:2]
    if abs(w * height - h * width) > max(width, height):
        raise FrameError(f"{name} frame: {w}x{h} does not have the camera's {width}x{height} aspect ratio")
    return image


def _check_size(size: tuple[int, int]) -> tuple[int, int]:
    w, h = size
    if not (isinstance(w, int) and isinstance(h, int) and 16 <= w <= 8192 and 16 <= h <= 8192):
        raise ValueError(f"output size must be two integers in 16..8192, got {size!r}")
    return w, h


class Compositor:
    """Builds composites for one rig. Holds the gain estimate between calls (reset with :meth:`reset`)."""

    def __init__(
        self,
        rig: RigConfig,
        *,
        plane: InspectionPlane | None = None,
        grid_step: int = 16,
        feather_px: float = 24.0,
        gain_alpha: float = 0.3,
    ) -> None:
        if grid_step < 2:
            raise ValueError(f"grid_step must be >= 2, got {grid_step}")
        self.rig = rig
        self.ptz_model = rig.ptz.model()
        self.omni_model = rig.omni.camera()
        self.plane = plane or InspectionPlane()
        self.grid_step = grid_step
        self.feather_px = feather_px
        self.gain_alpha = gain_alpha
        self._r_bo = rig.omni.r_bo()
        self._t_bo = rig.omni.t_bo()
        self._gain = np.ones(3)
        self._gain_measured = False
        self._scaled: dict[int, DualFisheye | KannalaBrandt] = {}
        self._paper: dict[int, PaperBaseline] = {}

    def reset(self) -> None:
        """Forget the gain estimate (a new scene or camera)."""
        self._gain = np.ones(3)
        self._gain_measured = False

    def _omni_at(self, width: int) -> DualFisheye | KannalaBrandt:
        """The omni model for a frame decoded at ``width`` pixels (frames may arrive downscaled)."""
        if width not in self._scaled:
            full = self.omni_model.width
            self._scaled[width] = self.omni_model if width == full else self.omni_model.scaled(width / full)
        return self._scaled[width]

    def compose(
        self,
        *,
        mode: str,
        ptz: Frame,
        omni: Frame | None,
        gimbal: AttitudeHistory,
        display_ns: int,
        size: tuple[int, int],
        zoom_mm: float | None = None,
        body: AttitudeHistory | None = None,
    ) -> Composite:
        """The view at ``display_ns`` in ``mode``; ``zoom_mm`` is the zoom now (default: the frame's)."""
        if mode not in MODES:
            raise ValueError(f"unknown compositor mode {mode!r}; choose one of {', '.join(MODES)}")
        size = _check_size(size)
        ptz_img = _check_image("ptz", ptz.image, self.ptz_model.width, self.ptz_model.height)
        if ptz.focal_mm is None:
            raise FrameError("ptz frame: missing focal length at capture (focal_mm)")
        focal_capture = self.ptz_model.check_focal(ptz.focal_mm)
        focal_display = self.ptz_model.check_focal(focal_capture if zoom_mm is None else zoom_mm)
        omni_img = None
        if omni is not None:
            omni_img = _check_image("omni", omni.image, self.omni_model.width, self.omni_model.height)
        job = self._job(
            ptz_img, capture_ns=ptz.capture_ns, omni=omni, gimbal=gimbal, display_ns=display_ns, body=body
        )
        job.k_cap = self.ptz_model.intrinsics(focal_capture, (ptz_img.shape[1], ptz_img.shape[0]))
        job.k_out = self.ptz_model.intrinsics(focal_display, size)
        job.size = size
        if mode == "delayed":
            image = as_image(cv2.resize(ptz_img, size, interpolation=cv2.INTER_AREA))
            fractions = (1.0, 0.0, 0.0)
        elif mode == "warp-only":
            image, fractions = self._warp_only(job)
        elif mode == "paper":
            image, fractions = self._paper_mode(job, omni)
        else:
            image, fractions = self._predictive(job, omni_img)
        meta = CompositeMeta(
            mode=mode,
            display_ns=int(display_ns),
            ptz_capture_ns=int(ptz.capture_ns),
            omni_capture_ns=None if omni is None else int(omni.capture_ns),
            content_age_s=(display_ns - ptz.capture_ns) / 1e9,
            omni_age_s=None if omni is None else (display_ns - omni.capture_ns) / 1e9,
            rotation_deg=math.degrees(rotation_angle(job.q_capture, job.q_display)),
            ptz_fraction=fractions[0],
            omni_fraction=fractions[1],
            empty_fraction=fractions[2],
            extrapolated_s=job.extrapolated_s,
            extrapolation_clamped=job.clamped,
            gain=(float(self._gain[0]), float(self._gain[1]), float(self._gain[2])),
        )
        return Composite(image, meta)

    def _job(
        self,
        ptz: Image,
        *,
        capture_ns: int,
        omni: Frame | None,
        gimbal: AttitudeHistory,
        display_ns: int,
        body: AttitudeHistory | None,
    ) -> _Job:
        now = gimbal.lookup(display_ns)
        q_capture = gimbal.at(capture_ns)
        job = _Job(
            ptz=ptz,
            size=(0, 0),
            k_cap=np.eye(3),
            k_out=np.eye(3),
            r_display=optical_rotation(now.q),
            r_capture=optical_rotation(q_capture),
            q_display=now.q,
            q_capture=q_capture,
            extrapolated_s=now.extrapolated_ns / 1e9,
            clamped=now.clamped,
        )
        if omni is not None:
            q_wb = IDENTITY_QUAT if body is None else body.at(omni.capture_ns)
            r_wb = quat_to_matrix(q_wb)
            job.r_wo = r_wb @ self._r_bo
            job.centre_o = r_wb @ self._t_bo
        return job

    def _warp_only(self, job: _Job) -> tuple[Image, tuple[float, float, float]]:
        g = job.homography
        image = as_image(cv2.warpPerspective(job.ptz, g, job.size))
        ptz_frac = self._ptz_coverage(job)
        return image, (ptz_frac, 0.0, 1.0 - ptz_frac)

    def _ptz_coverage(self, job: _Job) -> float:
        grid = grid_points(job.size[0], job.size[1], self.grid_step)
        src, front = apply_homography(np.linalg.inv(job.homography), grid)
        inside = front & (border_distance(src, job.ptz.shape[1], job.ptz.shape[0]) > 0)
        return float(inside.mean())

    def _paper_mode(self, job: _Job, omni: Frame | None) -> tuple[Image, tuple[float, float, float]]:
        if omni is None:
            return self._warp_only(job)
        model = self._omni_at(omni.image.shape[1])
        lens = model.front if isinstance(model, DualFisheye) else model
        baseline = self._paper.setdefault(omni.image.shape[1], PaperBaseline(lens))
        centre_p = np.zeros(3)
        image = baseline.compose(
            ptz=job.ptz,
            undistorted_omni=baseline.undistort(omni.image, omni.capture_ns),
            k_capture=job.k_cap,
            k_out=job.k_out,
            h_capture=plane_homography(job.r_capture, centre_p, job.r_wo, job.centre_o, self.plane),
            h_display=plane_homography(job.r_display, centre_p, job.r_wo, job.centre_o, self.plane),
            size=job.size,
        )
        ptz_frac = self._ptz_coverage(job)
        content = float(np.count_nonzero(image.max(axis=2)) / (job.size[0] * job.size[1]))
        return image, (ptz_frac, max(0.0, content - ptz_frac), 1.0 - content)

    def _omni_map(
        self, model: DualFisheye | KannalaBrandt, pixels: F64, job: _Job
    ) -> tuple[F64, NDArray[np.bool_], NDArray[np.int8]]:
        rays_w = display_rays(job.k_out, job.r_display, pixels)
        rays_o = rays_in_omni(
            rays_w, centre_p=np.zeros(3), centre_o=job.centre_o, r_wo=job.r_wo, plane=self.plane
        )
        return project_omni(model, rays_o)

    def _coarse(self, job: _Job, model: DualFisheye | KannalaBrandt | None) -> _Coarse:
        """PTZ feather weights and omni map on the coarse grid of output pixels."""
        width, height = job.size
        grid = grid_points(width, height, self.grid_step)
        capture = (job.ptz.shape[1], job.ptz.shape[0])
        src, front = apply_homography(np.linalg.inv(job.homography), grid)
        edges = edge_distances(src, *capture)
        ptz_in = front & (edges.min(axis=0) > 0)
        # Feather only along frame edges that show in the output, over feather_px output pixels
        # (captured pixels scaled by the zoom ratio).
        seen = visible_edges(job.homography, capture, job.size)
        if seen.any():
            dist = edges[seen].min(axis=0) * (job.k_out[0, 0] / job.k_cap[0, 0])
            weight = np.where(ptz_in, np.clip(dist / self.feather_px, 0.0, 1.0), 0.0)
        else:
            weight = ptz_in.astype(np.float64)
        if model is None:
            shape = weight.shape
            return _Coarse(
                grid,
                ptz_in.astype(np.float64),
                np.zeros(grid.shape),
                np.zeros(shape, bool),
                np.zeros(shape, np.int8),
            )
        omni_uv, omni_ok, lens = self._omni_map(model, grid, job)
        # Where the omni has nothing, the PTZ is used at full weight right up to its edge.
        weight = np.where(omni_ok, weight, ptz_in.astype(np.float64))
        return _Coarse(grid, weight, omni_uv, omni_ok, lens)

    def _predictive(self, job: _Job, omni: Image | None) -> tuple[Image, tuple[float, float, float]]:
        width, height = job.size
        model = None if omni is None else self._omni_at(omni.shape[1])
        c = self._coarse(job, model)
        fractions = (
            float(np.mean(c.weight >= 0.5)),
            float(np.mean(c.omni_ok & (c.weight < 0.5))),
            float(np.mean(~c.omni_ok & (c.weight <= 0.0))),
        )
        out = np.zeros((height, width, 3), np.uint8)
        # Each source is resampled only over the box of grid cells that use it, straight into the output.
        omni_box = cell_box(c.omni_ok & (c.weight < 1.0), width, height)
        ptz_box = cell_box(c.weight > 0.0, width, height)
        if ptz_box is not None:
            x0, y0, x1, y1 = ptz_box
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            cv2.warpPerspective(job.ptz, shift @ job.homography, (x1 - x0, y1 - y0), dst=out[y0:y1, x0:x1])
        if omni is not None and model is not None and omni_box is not None:
            filled = self._fill(job, omni, model, c, omni_box)
            if ptz_box is not None:
                self._match_gain(job, filled, omni_box, c)
            lut = self._gain_lut()
            if lut is not None:
                cv2.LUT(filled, lut, dst=filled)
            x0, y0, x1, y1 = omni_box
            view = out[y0:y1, x0:x1]
            if ptz_box is None:
                view[...] = filled
            else:  # outside the PTZ footprint the weight is 0, so this also copies the pure fill
                w = upsample(c.weight, width, height, omni_box)
                cv2.blendLinear(view, filled, w, 1.0 - w, dst=view)
        return out, fractions

    def _fill(
        self,
        job: _Job,
        omni: Image,
        model: DualFisheye | KannalaBrandt,
        c: _Coarse,
        box: tuple[int, int, int, int],
    ) -> Image:
        """The omni image remapped into output ``box`` (x0, y0, x1, y1), black where it sees nothing."""
        width, height = job.size
        x0, y0, x1, y1 = box
        map_x = upsample(c.omni_uv[..., 0], width, height, box)
        map_y = upsample(c.omni_uv[..., 1], width, height, box)
        cells = mixed_cells(c.lens)
        if cells.any():  # the two lenses meet inside these cells: map their pixels exactly
            pixels = cell_pixels(cells, width, height)
            keep = (pixels[:, 0] >= x0) & (pixels[:, 0] < x1) & (pixels[:, 1] >= y0) & (pixels[:, 1] < y1)
            pixels = pixels[keep]
            exact, _, _ = self._omni_map(model, pixels, job)
            rows, cols = pixels[:, 1].astype(np.intp) - y0, pixels[:, 0].astype(np.intp) - x0
            map_x[rows, cols] = exact[:, 0]
            map_y[rows, cols] = exact[:, 1]
        filled = as_image(cv2.remap(omni, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT))
        if not c.omni_ok.all():
            valid = upsample(c.omni_ok.astype(np.float32), width, height, box) > 0.5
            filled = as_image(cv2.bitwise_and(filled, filled, mask=valid.astype(np.uint8)))
        return filled

    def _gain_lut(self) -> Image | None:
        """Per-channel lookup table applying the gain (faster than a multiply on uint8); None if identity."""
        if float(np.max(np.abs(self._gain - 1.0))) * 255 < 0.5:
            return None
        levels = np.arange(256, dtype=np.float64)[:, None] * self._gain[None, :]
        return np.clip(levels + 0.5, 0, 255).astype(np.uint8).reshape(1, 256, 3)

    def _match_gain(self, job: _Job, filled: Image, box: tuple[int, int, int, int], c: _Coarse) -> None:
        """Per-channel gain so the omni fill matches the PTZ exposure where both see the scene."""
        if self.gain_alpha <= 0:
            return
        x0, y0, x1, y1 = box
        gx, gy = c.grid[..., 0], c.grid[..., 1]
        both = c.omni_ok & (c.weight >= 1.0) & (gx >= x0) & (gx < x1) & (gy >= y0) & (gy < y1)
        if np.count_nonzero(both) < 16:
            return
        points = c.grid[both]
        src, _ = apply_homography(np.linalg.inv(job.homography), points)
        sx = np.clip(src[:, 0].round(), 0, job.ptz.shape[1] - 1).astype(np.intp)
        sy = np.clip(src[:, 1].round(), 0, job.ptz.shape[0] - 1).astype(np.intp)
        p = job.ptz[sy, sx].astype(np.float64).sum(axis=0)
        o = filled[points[:, 1].round().astype(np.intp) - y0, points[:, 0].round().astype(np.intp) - x0]
        measured = np.clip(p / np.maximum(o.astype(np.float64).sum(axis=0), 1.0), 0.5, 2.0)
        alpha = self.gain_alpha if self._gain_measured else 1.0
        self._gain = (1 - alpha) * self._gain + alpha * measured
        self._gain_measured = True
