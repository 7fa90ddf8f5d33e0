"""A fisheye lens's Kannala-Brandt intrinsics from views of a board (``cv2.fisheye.calibrate``), with the
reprojection error of each view; views far worse than the rest are dropped, with the reason, and the fit
made again without them."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from teleview.calibrate.fitting import (
    CalibrationError,
    Detection,
    ViewError,
    fit_dropping_outliers,
)
from teleview.common.cameras import F64, KannalaBrandt

__all__ = ["CalibrationError", "Detection", "FisheyeFit", "calibrate_fisheye", "projection_error_px"]

#: cv2.fisheye takes rays within 90° of the axis only: points the first guess puts beyond this are left out
#: (a 190° lens's rim is reached by extrapolating the fit, which the error over the lens checks).
MAX_FIT_THETA_DEG = 85.0
#: Fewer views than this do not pin a fisheye's four distortion terms down.
MIN_VIEWS = 10


@dataclass(frozen=True)
class FisheyeFit:
    lens: KannalaBrandt
    rms_px: float
    views: list[ViewError]
    dropped: list[tuple[str, str]] = field(default_factory=list)  # (view, why)
    residuals: dict[str, F64] = field(default_factory=dict)  # view -> fitted minus found, pixels (N, 2)


def _project(params: F64, board: F64) -> F64:
    """Kannala-Brandt pixels of ``board`` points (N, 3) under ``params``: fx, fy, cx, cy, k1-k4, then the
    view's rotation vector and translation. Unlike ``cv2.fisheye`` it takes rays beyond 90° off the axis."""
    fx, fy, cx, cy, k1, k2, k3, k4 = params[:8]
    rotation, _ = cv2.Rodrigues(params[8:11])
    cam = board @ rotation.T + params[11:14]
    radius = np.hypot(cam[:, 0], cam[:, 1])
    theta = np.arctan2(radius, cam[:, 2])
    t2 = theta * theta
    theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    scale = np.where(radius > 1e-12, theta_d / np.maximum(radius, 1e-12), 1.0)
    return np.column_stack([fx * cam[:, 0] * scale + cx, fy * cam[:, 1] * scale + cy])


def _refine(
    detections: Sequence[Detection], k: F64, d: F64, poses: list[tuple[F64, F64]]
) -> tuple[F64, F64, list[F64]]:
    """All parameters refined together on every point, the rim's beyond 90° too (scipy's least squares;
    ``cv2.fisheye`` gave the start)."""
    from scipy.optimize import least_squares  # noqa: PLC0415 - the fit's only user

    start = np.concatenate([[k[0, 0], k[1, 1], k[0, 2], k[1, 2]], d, *(np.concatenate(p) for p in poses)])

    def residuals(x: F64) -> F64:
        parts = [
            (_project(np.concatenate([x[:8], x[8 + 6 * i : 14 + 6 * i]]), det.board) - det.pixels).ravel()
            for i, det in enumerate(detections)
        ]
        return np.concatenate(parts)

    done = least_squares(residuals, start, method="lm", x_scale="jac")
    x = done.x
    diffs = [
        _project(np.concatenate([x[:8], x[8 + 6 * i : 14 + 6 * i]]), det.board) - det.pixels
        for i, det in enumerate(detections)
    ]
    kk = np.array([[x[0], 0.0, x[2]], [0.0, x[1], x[3]], [0.0, 0.0, 1.0]])
    return kk, x[4:8], diffs


def _fit(
    detections: Sequence[Detection], size: tuple[int, int], guess: KannalaBrandt
) -> tuple[F64, F64, list[F64]]:
    inner = [_within_fit(d, guess) for d in detections]
    objects = [d.board.reshape(-1, 1, 3).astype(np.float64) for d in inner]
    images = [d.pixels.reshape(-1, 1, 2).astype(np.float64) for d in inner]
    flags = (
        cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
        | cv2.fisheye.CALIB_FIX_SKEW
        | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
    )
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)
    try:
        _, k, d, rvecs, tvecs = cv2.fisheye.calibrate(
            objects,
            images,
            size,
            guess.matrix.copy(),
            guess.distortion.reshape(4, 1).copy(),
            flags=flags,
            criteria=criteria,
        )
    except cv2.error as exc:
        raise CalibrationError(
            "the fit cannot start from the corners found: views of another board (check --board) or "
            f"another camera? (cv2.fisheye: {' '.join(str(exc).split())[-160:]})"
        ) from None
    poses = [
        (np.asarray(r, np.float64).reshape(3), np.asarray(t, np.float64).reshape(3))
        for r, t in zip(rvecs, tvecs, strict=True)
    ]
    return _refine(detections, np.asarray(k, np.float64), np.asarray(d, np.float64).reshape(4), poses)


def _within_fit(detection: Detection, guess: KannalaBrandt) -> Detection:
    """The detection's points that the first guess (equidistant) puts within ``MAX_FIT_THETA_DEG``."""
    radius = np.hypot(detection.pixels[:, 0] - guess.cx, detection.pixels[:, 1] - guess.cy)
    keep = radius / guess.fx < math.radians(MAX_FIT_THETA_DEG)
    return Detection(detection.name, detection.board[keep], detection.pixels[keep])


def calibrate_fisheye(
    detections: Sequence[Detection], size: tuple[int, int], *, max_theta_deg: float = 95.0
) -> FisheyeFit:
    """The lens of ``size`` (width, height) from ``detections``; :class:`CalibrationError` when there are
    too few views (before and after the outliers are dropped)."""
    width, height = size
    f = min(width, height) / (2 * math.radians(max_theta_deg))  # equidistant: the field across the image
    guess = KannalaBrandt(
        f, f, (width - 1) / 2, (height - 1) / 2, width=width, height=height, max_theta_deg=max_theta_deg
    )
    views = [d for d in detections if len(_within_fit(d, guess).pixels) >= 6]

    def fit(kept: Sequence[Detection]) -> tuple[tuple[F64, F64], list[F64]]:
        k, d, diffs = _fit(kept, size, guess)
        return (k, d), diffs

    done = fit_dropping_outliers(views, fit, min_views=MIN_VIEWS)
    k, d = done.result
    lens = KannalaBrandt(
        fx=float(k[0, 0]),
        fy=float(k[1, 1]),
        cx=float(k[0, 2]),
        cy=float(k[1, 2]),
        k=(float(d[0]), float(d[1]), float(d[2]), float(d[3])),
        width=width,
        height=height,
        max_theta_deg=max_theta_deg,
    )
    return FisheyeFit(lens, done.rms_px, done.views, done.dropped, done.residuals)


def projection_error_px(
    truth: KannalaBrandt, fitted: KannalaBrandt, *, step: int = 8, max_theta_deg: float | None = None
) -> float:
    """The largest distance between where ``truth`` and ``fitted`` put the same ray, over the lens's field
    (out to ``max_theta_deg``, default the truth's field), pixels."""
    from teleview.common.cameras import pixel_grid  # noqa: PLC0415

    rays, valid = truth.unproject(pixel_grid(truth.width, truth.height, step))
    if max_theta_deg is not None:
        valid &= rays[..., 2] >= math.cos(math.radians(max_theta_deg))
    mine, _ = truth.project(rays[valid])
    theirs, _ = fitted.project(rays[valid])
    return float(np.max(np.linalg.norm(mine - theirs, axis=-1)))
