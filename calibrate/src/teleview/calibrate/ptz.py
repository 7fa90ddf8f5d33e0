"""The PTZ camera's pinhole intrinsics and distortion at each zoom step (``cv2.calibrateCamera``), the
focal length as a monotone function of the zoom command, and the principal point's drift over zoom."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from teleview.calibrate.fitting import CalibrationError, Detection, Fitted, fit_dropping_outliers, rms
from teleview.common.cameras import F64

#: Fewer views than this at one zoom step leave the focal length and distortion loose.
MIN_VIEWS = 8
#: A view that fits a focal length this far (relative) from its step's far better was taken at another zoom.
OTHER_ZOOM = 0.05
FOCAL_SCALES = np.linspace(0.7, 1.4, 71)
#: Distortion fitted: k1, k2, p1, p2 (k3 held at 0: a zoom lens's narrow field does not pin it down).
FLAGS = cv2.CALIB_FIX_K3


@dataclass(frozen=True)
class ZoomCalibration:
    """One zoom step: the zoom command, the intrinsics (native pixels) and OpenCV's 5 distortion terms."""

    zoom_mm: float
    k: F64
    dist: F64


def _project(k: F64, dist: F64, rvec: F64, tvec: F64, board: F64) -> F64:
    pixels, _ = cv2.projectPoints(board.reshape(-1, 1, 3), rvec, tvec, k, dist)
    return np.asarray(pixels, np.float64).reshape(-1, 2)


def _calibrate(views: Sequence[Detection], size: tuple[int, int], flags: int) -> tuple[F64, F64, list[F64]]:
    objects = [v.board.reshape(-1, 1, 3).astype(np.float32) for v in views]
    images = [v.pixels.reshape(-1, 1, 2).astype(np.float32) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        _, k, dist, rvecs, tvecs = cv2.calibrateCamera(
            objects, images, size, None, None, flags=flags, criteria=criteria
        )
    except cv2.error as exc:
        raise CalibrationError(
            f"the fit cannot start from the corners found (cv2: {' '.join(str(exc).split())[-160:]})"
        ) from None
    k, dist = np.asarray(k, np.float64), np.asarray(dist, np.float64).reshape(-1)
    diffs = [
        _project(k, dist, np.asarray(r, np.float64), np.asarray(t, np.float64), v.board) - v.pixels
        for v, r, t in zip(views, rvecs, tvecs, strict=True)
    ]
    return k, dist, diffs


def _own_focal(view: Detection, k: F64, dist: F64) -> tuple[float, float, float]:
    """The view alone at the step's focal length and at the focal length (a scale of it, 0.7-1.4) that
    fits it best: (error at the step's, best error, best scale)."""
    fits = []
    for scale in FOCAL_SCALES:
        kk = k.copy()
        kk[:2, :2] *= scale
        _, rvec, tvec = cv2.solvePnP(view.board.reshape(-1, 1, 3), view.pixels.reshape(-1, 1, 2), kk, dist)
        fits.append(
            (
                rms(
                    _project(kk, dist, np.asarray(rvec, np.float64), np.asarray(tvec, np.float64), view.board)
                    - view.pixels
                ),
                float(scale),
            )
        )
    at_step = min(fits, key=lambda f: abs(f[1] - 1))[0]
    best, scale = min(fits)
    return at_step, best, scale


def _other_zoom(views: Sequence[Detection], size: tuple[int, int], zoom_mm: float) -> None:
    """:class:`CalibrationError` naming the views that another focal length fits far better than the
    step's, when they are many: views from two zooms mixed at one step. One camera fits such a mix with
    small errors (each view's distance makes up for the focal length); each view alone does not."""
    k, dist, _ = _calibrate(views, size, FLAGS)
    other = []
    for v in views:
        at_step, best, scale = _own_focal(v, k, dist)
        if abs(scale - 1) > OTHER_ZOOM and at_step > 2 * best:
            other.append((v.name, scale))
    if len(other) >= max(2, len(views) // 5):
        groups = [[o for o in other if (o[1] < 1) == below] for below in (True, False)]
        named = [
            f"{len(g)} near {np.median([s for _, s in g]):.2f}x (e.g. {', '.join(n for n, _ in g[:3])})"
            for g in groups
            if g
        ]
        raise CalibrationError(
            f"zoom {zoom_mm:g}: views from two different zooms are mixed: one focal length fits them all "
            f"({k[0, 0]:.0f} px) but each alone fits another far better: {' and '.join(named)}; capture "
            "each zoom step on its own"
        )


def calibrate_zoom(
    detections: Sequence[Detection], size: tuple[int, int], zoom_mm: float
) -> Fitted[ZoomCalibration]:
    """The PTZ at one zoom step from views of a board at that zoom; :class:`CalibrationError` for too
    few views, or views of another zoom among them."""
    if len(detections) < MIN_VIEWS:
        raise CalibrationError(
            f"zoom {zoom_mm:g}: {len(detections)} views with the board found; at least {MIN_VIEWS} are needed"
        )
    _other_zoom(detections, size, zoom_mm)

    def fit(kept: Sequence[Detection]) -> tuple[ZoomCalibration, list[F64]]:
        k, dist, diffs = _calibrate(kept, size, FLAGS)
        return ZoomCalibration(zoom_mm, k, dist), diffs

    return fit_dropping_outliers(detections, fit, min_views=MIN_VIEWS, what=f"zoom {zoom_mm:g}: views")


def monotone_focal(steps: Sequence[ZoomCalibration]) -> F64:
    """Each step's focal length (fx, fy) made non-decreasing in the zoom command (SciPy's isotonic
    regression): a zoom lens's focal length only grows with the command, so a dip is measurement noise."""
    from scipy.optimize import isotonic_regression  # noqa: PLC0415 - the fit's only user

    fx = np.array([s.k[0, 0] for s in steps])
    fy = np.array([s.k[1, 1] for s in steps])
    return np.column_stack([isotonic_regression(fx).x, isotonic_regression(fy).x])
