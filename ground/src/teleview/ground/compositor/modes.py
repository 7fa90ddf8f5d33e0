"""The compositor: the predicted PTZ view at display time, filled from the omni camera (design §4).

Modes:
  ``predictive`` PTZ homography + direct fisheye remap on a coarse grid, feathered seam, gain match.
  ``paper``      seed 000's steps 5-8 literally (:mod:`teleview.ground.paper`).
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
    Quat,
    optical_rotation,
    quat_to_matrix,
    rotation_angle,
)
from teleview.common.grid import grid_points
from teleview.common.images import Image, as_image
from teleview.common.rig import RigConfig
from teleview.common.sections import DISPLAY_MODES
from teleview.ground.compositor.omni_fill import MAX_OMNI_STRIDE
from teleview.ground.compositor.predictive import PredictiveCompositor
from teleview.ground.compositor.view import CompositeView, Motion
from teleview.ground.history import AttitudeHistory
from teleview.ground.paper import PaperBaseline, plane_homography
from teleview.ground.predict import InspectionPlane, apply_homography, border_distance
from teleview.ground.regions import region_labels

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
MODES = DISPLAY_MODES


class FrameError(ValueError):
    """A frame the compositor cannot use (wrong shape, dtype, or missing zoom)."""


@dataclass(frozen=True)
class Frame:
    """A decoded camera frame: BGR pixels, capture time (ground clock, ns), zoom at capture (PTZ only), and
    the stream's number of the picture (a repeat keeps the number of the picture it repeats)."""

    image: Image
    capture_ns: int
    focal_mm: float | None = None
    seq: int = 0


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
    #: The gimbal attitude the view was made for (display time plus any look-ahead).
    q_display: Quat = field(default_factory=IDENTITY_QUAT.copy)
    #: The gimbal attitude the PTZ frame was captured at, as the history had it when the view was made.
    q_capture: Quat = field(default_factory=IDENTITY_QUAT.copy)


@dataclass(frozen=True)
class Composite:
    image: Image
    meta: CompositeMeta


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
        max_omni_stride: int = MAX_OMNI_STRIDE,
        parallel: bool = True,
    ) -> None:
        self.rig = rig
        self.ptz_model = rig.ptz.model()
        self.omni_model = rig.omni.camera()
        self.plane = plane or InspectionPlane()
        self.grid_step = grid_step
        self.feather_px = feather_px
        self._predictive = PredictiveCompositor(
            plane=self.plane,
            grid_step=grid_step,
            feather_px=feather_px,
            gain_alpha=gain_alpha,
            max_omni_stride=max_omni_stride,
            parallel=parallel,
        )
        self._r_bo = rig.omni.r_bo()
        self._t_bo = rig.omni.t_bo()
        self._scaled: dict[int, DualFisheye | KannalaBrandt] = {}
        self._paper: dict[int, PaperBaseline] = {}

    def reset(self) -> None:
        """Forget the gain estimate (a new scene or camera)."""
        self._predictive.reset()

    @property
    def gain(self) -> F64:
        """The omni's exposure gain to the PTZ's (B, G, R), as the last composite measured it."""
        return np.asarray(self._predictive.exposure.gain, np.float64)

    def measure_gain(
        self, *, ptz: Frame, omni: Frame, gimbal: AttitudeHistory, body: AttitudeHistory | None = None
    ) -> bool:
        """Measure the omni's exposure gain on a pair of pictures without composing them: over the PTZ
        picture at its own capture attitude (all of it PTZ, at a quarter of its size), where the omni sees
        the same scene. Once per new pair, as a composite measures it; :attr:`gain` has the estimate.
        Whether it measured (False: this pair was measured before, or the two see too little in common)."""
        if self._predictive.exposure.measured_on(ptz.image, omni.image):
            return False
        size = (max(16, ptz.image.shape[1] // 4), max(16, ptz.image.shape[0] // 4))
        view = self.view(ptz=ptz, omni=omni, gimbal=gimbal, display_ns=ptz.capture_ns, size=size, body=body)
        return self._predictive.measure_gain(view, omni.image, self.omni_at(omni.image.shape[1]))

    def regions(self, size: tuple[int, int]) -> NDArray[np.uint8]:
        """Where each pixel of the last ``predictive`` composite (of ``size``) came from
        (:func:`teleview.ground.regions.region_labels`)."""
        coarse = self._predictive.last_coarse
        if coarse is None:
            raise ValueError("no predictive composite made yet")
        return region_labels(coarse, size)

    def omni_at(self, width: int) -> DualFisheye | KannalaBrandt:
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
        ahead_ns: int = 0,
        motion: Motion | None = None,
    ) -> Composite:
        """The view at ``display_ns`` in ``mode``; ``zoom_mm`` is the zoom now (default: the frame's).

        ``ahead_ns`` predicts the gimbal's attitude that much later than ``display_ns``: for the time the
        view will reach the operator's eye (encode, network, the page's paint), not the time it is made.
        """
        if mode not in MODES:
            raise ValueError(f"unknown compositor mode {mode!r}; choose one of {', '.join(MODES)}")
        job = self.view(
            ptz=ptz,
            omni=omni,
            gimbal=gimbal,
            display_ns=display_ns,
            size=size,
            zoom_mm=zoom_mm,
            body=body,
            ahead_ns=ahead_ns,
            motion=motion,
        )
        omni_img = None if omni is None else omni.image
        image, fractions = self._render_mode(mode, job, job.ptz, omni, omni_img)
        meta = self._meta(mode, job, ptz=ptz, omni=omni, display_ns=display_ns, fractions=fractions)
        return Composite(image, meta)

    def view(
        self,
        *,
        ptz: Frame,
        omni: Frame | None,
        gimbal: AttitudeHistory,
        display_ns: int,
        size: tuple[int, int],
        zoom_mm: float | None = None,
        body: AttitudeHistory | None = None,
        ahead_ns: int = 0,
        motion: Motion | None = None,
    ) -> CompositeView:
        """What the view at ``display_ns`` (and ``ahead_ns``) is made of, each input checked: the
        attitudes, intrinsics and the omni's pose (:meth:`compose` renders it; the page takes it)."""
        if ahead_ns < 0:
            raise ValueError(f"ahead_ns must be >= 0, got {ahead_ns}")
        size = _check_size(size)
        ptz_img = _check_image("ptz", ptz.image, self.ptz_model.width, self.ptz_model.height)
        if ptz.focal_mm is None:
            raise FrameError("ptz frame: missing focal length at capture (focal_mm)")
        focal_capture = self.ptz_model.check_focal(ptz.focal_mm)
        focal_display = self.ptz_model.check_focal(focal_capture if zoom_mm is None else zoom_mm)
        if omni is not None:
            _check_image("omni", omni.image, self.omni_model.width, self.omni_model.height)
        job = self._view(
            ptz_img,
            capture_ns=ptz.capture_ns,
            omni=omni,
            gimbal=gimbal,
            display_ns=display_ns + ahead_ns,
            body=body,
        )
        job.k_cap = self.ptz_model.intrinsics(focal_capture, (ptz_img.shape[1], ptz_img.shape[0]))
        job.k_out = self.ptz_model.intrinsics(focal_display, size)
        job.size = size
        plane = self.plane if motion is None or motion.plane is None else motion.plane
        if motion is not None and not plane.at_infinity:  # at infinity a move changes nothing
            job.centre_capture = np.asarray(motion.ptz_capture, np.float64)
            job.centre_o = job.centre_o + np.asarray(motion.omni_capture, np.float64)
            job.plane = plane
        return job

    def _render_mode(
        self, mode: str, job: CompositeView, ptz_img: Image, omni: Frame | None, omni_img: Image | None
    ) -> tuple[Image, tuple[float, float, float]]:
        if mode == "delayed":
            return as_image(cv2.resize(ptz_img, job.size, interpolation=cv2.INTER_AREA)), (1.0, 0.0, 0.0)
        if mode == "warp-only":
            return self._warp_only(job)
        if mode == "paper":
            return self._paper_mode(job, omni)
        model = None if omni_img is None else self.omni_at(omni_img.shape[1])
        return self._predictive.render(job, omni_img, model)

    def _meta(
        self,
        mode: str,
        job: CompositeView,
        *,
        ptz: Frame,
        omni: Frame | None,
        display_ns: int,
        fractions: tuple[float, float, float],
    ) -> CompositeMeta:
        gain = self._predictive.exposure.gain
        return CompositeMeta(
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
            gain=(float(gain[0]), float(gain[1]), float(gain[2])),
            q_display=job.q_display,
            q_capture=job.q_capture,
        )

    def _view(
        self,
        ptz: Image,
        *,
        capture_ns: int,
        omni: Frame | None,
        gimbal: AttitudeHistory,
        display_ns: int,
        body: AttitudeHistory | None,
    ) -> CompositeView:
        now = gimbal.lookup(display_ns)
        q_capture = gimbal.at(capture_ns)
        job = CompositeView(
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
            job.r_wo, job.centre_o = self.omni_pose(body, omni.capture_ns)
        return job

    def omni_pose(self, body: AttitudeHistory | None, capture_ns: int) -> tuple[F64, F64]:
        """The omni camera's frame in the world and its centre from the PTZ's (m), for a picture captured at
        ``capture_ns`` (the body level without a body history)."""
        r_wb = quat_to_matrix(IDENTITY_QUAT if body is None else body.at(capture_ns))
        return r_wb @ self._r_bo, r_wb @ self._t_bo

    def _warp_only(self, job: CompositeView) -> tuple[Image, tuple[float, float, float]]:
        g = job.homography
        image = as_image(cv2.warpPerspective(job.ptz, g, job.size))
        ptz_frac = self._ptz_coverage(job)
        return image, (ptz_frac, 0.0, 1.0 - ptz_frac)

    def _ptz_coverage(self, job: CompositeView) -> float:
        grid = grid_points(job.size[0], job.size[1], self.grid_step)
        src, front = apply_homography(np.linalg.inv(job.homography), grid)
        inside = front & (border_distance(src, job.ptz.shape[1], job.ptz.shape[0]) > 0)
        return float(inside.mean())

    def _paper_mode(self, job: CompositeView, omni: Frame | None) -> tuple[Image, tuple[float, float, float]]:
        if omni is None:
            return self._warp_only(job)
        model = self.omni_at(omni.image.shape[1])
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
