"""The omni camera's rotation and offset in the body (the gimbal's zero) and the back lens's rotation
from the front, from board placements each seen by the PTZ (at a known gimbal attitude) and the omni
camera: every corner of every view fitted at once (SciPy's least squares), the board's pose in the body
per placement among the unknowns."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from teleview.calibrate.fitting import CalibrationError, Detection, Fitted, fit_dropping_outliers
from teleview.common.cameras import F64, DualFisheye, KannalaBrandt
from teleview.common.geometry import R_BODY_OPTICAL

#: Fewer placements than this leave the rotation loose.
MIN_PLACEMENTS = 5


@dataclass(frozen=True)
class Placement:
    """A board placement: the gimbal's attitude in the body, the PTZ's intrinsics and distortion at the
    view's zoom, and the board found in both cameras."""

    name: str
    r_bp: F64  # the PTZ's optical frame in the body at the view's attitude
    k: F64
    dist: F64
    ptz: Detection
    omni: Detection

    @property
    def pixels(self) -> F64:
        return np.vstack([self.ptz.pixels, self.omni.pixels])


@dataclass(frozen=True)
class Extrinsics:
    r_bo: F64  # the omni's optical frame in the body
    t_bo: F64  # metres, FRD
    back_tilt_deg: tuple[float, float, float]
    ptz_rms_px: float
    omni_rms_px: float


def rotvec(r: F64) -> F64:
    return np.asarray(cv2.Rodrigues(np.asarray(r, np.float64))[0], np.float64).reshape(3)


def matrix(v: F64) -> F64:
    return np.asarray(cv2.Rodrigues(np.asarray(v, np.float64).reshape(3))[0], np.float64)


def _board_in_body(p: Placement) -> F64:
    """The board's pose in the body from the PTZ alone (the fit's start): rotation vector, translation."""
    ok, rvec, tvec = cv2.solvePnP(p.ptz.board.reshape(-1, 1, 3), p.ptz.pixels.reshape(-1, 1, 2), p.k, p.dist)
    if not ok:
        raise CalibrationError(f"{p.name}: the board's pose cannot be found from the PTZ view")
    return np.concatenate(
        [rotvec(p.r_bp @ matrix(np.asarray(rvec, np.float64))), p.r_bp @ np.asarray(tvec).reshape(3)]
    )


class _Model:
    """The unknowns as one vector: the omni's rotation (a change of the start's) and offset, the back
    lens's tilt (degrees), then each placement's board pose in the body."""

    def __init__(
        self, omni: DualFisheye | KannalaBrandt, r_bo: F64, t_bo: F64, fix_translation: bool
    ) -> None:
        self.omni, self.r_bo0, self.t_bo0, self.fix_translation = omni, r_bo, t_bo, fix_translation

    def start(self, placements: Sequence[Placement]) -> F64:
        tilt = self.omni.back_tilt_deg if isinstance(self.omni, DualFisheye) else (0.0, 0.0, 0.0)
        head = [np.zeros(3), np.zeros(3) if self.fix_translation else self.t_bo0, np.asarray(tilt)]
        return np.concatenate([*head, *(_board_in_body(p) for p in placements)])

    def extrinsics(self, x: F64) -> tuple[F64, F64, tuple[float, float, float]]:
        t_bo = self.t_bo0 if self.fix_translation else x[3:6]
        return matrix(x[:3]) @ self.r_bo0, t_bo, (float(x[6]), float(x[7]), float(x[8]))

    def residuals(self, x: F64, placements: Sequence[Placement]) -> list[tuple[F64, F64]]:
        """Each placement's (PTZ, omni) fitted minus found pixels."""
        r_bo, t_bo, tilt = self.extrinsics(x)
        omni = self.omni
        if isinstance(omni, DualFisheye):
            omni = DualFisheye(omni.front, omni.back, back_tilt_deg=tilt)
        out = []
        for i, p in enumerate(placements):
            board = x[9 + 6 * i : 15 + 6 * i]
            r_b, t_b = matrix(board[:3]), board[3:]
            rvec, tvec = rotvec(p.r_bp.T @ r_b), p.r_bp.T @ t_b
            fitted, _ = cv2.projectPoints(p.ptz.board.reshape(-1, 1, 3), rvec, tvec, p.k, p.dist)
            in_omni = (p.omni.board @ r_b.T + t_b - t_bo) @ r_bo
            uv = omni.project(in_omni)[0]
            out.append((np.asarray(fitted, np.float64).reshape(-1, 2) - p.ptz.pixels, uv - p.omni.pixels))
        return out


def calibrate_extrinsics(
    placements: Sequence[Placement],
    omni: DualFisheye | KannalaBrandt,
    *,
    r_bo: F64,
    t_bo: F64,
    fix_translation: bool = False,
) -> Fitted[Extrinsics]:
    """The extrinsics from ``placements``, starting from ``r_bo``, ``t_bo`` (the rig file's) and the omni
    model's back-lens tilt; ``fix_translation`` keeps ``t_bo`` (the rig drawing's) instead of fitting it."""
    from scipy.optimize import least_squares  # noqa: PLC0415 - the fit's only user

    model = _Model(omni, r_bo, t_bo, fix_translation)
    backs = any(np.any(p.omni.pixels[:, 0] >= getattr(omni, "front", omni).width - 0.5) for p in placements)

    def fit(kept: Sequence[Placement]) -> tuple[Extrinsics, list[F64]]:
        start = model.start(kept)
        free = np.ones(len(start), bool)
        free[3:6] = not fix_translation
        free[6:9] = backs and isinstance(omni, DualFisheye)

        def flat(y: F64) -> F64:
            x = start.copy()
            x[free] = y
            return np.concatenate(
                [np.concatenate([a.ravel(), b.ravel()]) for a, b in model.residuals(x, kept)]
            )

        done = least_squares(flat, start[free], method="trf", x_scale="jac")
        x = start.copy()
        x[free] = done.x
        pairs = model.residuals(x, kept)
        ptz_rms = math.sqrt(float(np.mean([np.mean(np.sum(a**2, -1)) for a, _ in pairs])))
        omni_rms = math.sqrt(float(np.mean([np.mean(np.sum(b**2, -1)) for _, b in pairs])))
        return Extrinsics(*model.extrinsics(x), ptz_rms, omni_rms), [np.vstack(pair) for pair in pairs]

    return fit_dropping_outliers(placements, fit, min_views=MIN_PLACEMENTS, what="placements")


def ptz_rotation(r_body_gimbal: F64) -> F64:
    """The PTZ's optical frame in the body at a gimbal rotation (body FRD axes of the gimbal's last link)."""
    return np.asarray(r_body_gimbal @ R_BODY_OPTICAL)
