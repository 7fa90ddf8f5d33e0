"""The target's pose from three feature points (seed 001 §3.3): the rigid transform that brings the
observed points p_o onto the desired points p_d, by SVD (Arun et al., Kabsch; equations 3.15-3.19), and
its expression in the TCP frame (3.20-3.21).

All transforms are 4x4 homogeneous matrices; points are rows of an (N, 3) array, N >= 3, in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class PoseError(ValueError):
    """Points from which no pose follows; the message says why."""


def kabsch(p_o: F64, p_d: F64) -> tuple[F64, F64]:
    """(R_c, t_c) minimising Σ|R p_o + t - p_d|² (3.14): centroids (3.15), M (3.16), SVD (3.17),
    R_c = V Uᵀ (3.18) with the reflection case turned into the nearest rotation, t_c (3.19)."""
    po, pd = np.asarray(p_o, np.float64), np.asarray(p_d, np.float64)
    if po.shape != pd.shape or po.ndim != 2 or po.shape[1] != 3 or po.shape[0] < 3:
        raise PoseError(f"need two (N, 3) arrays of the same shape, N >= 3; got {po.shape} and {pd.shape}")
    if not (np.all(np.isfinite(po)) and np.all(np.isfinite(pd))):
        raise PoseError("points must be finite")
    oc, dc = po.mean(axis=0), pd.mean(axis=0)
    m = (po - oc).T @ (pd - dc)  # Σ (p_o - p_ocen)(p_d - p_dcen)ᵀ
    u, s, vt = np.linalg.svd(m)
    if s[1] < 1e-12 * max(1.0, s[0]):
        raise PoseError("the points are collinear: their rotation about the line is undetermined")
    v = vt.T
    d = np.sign(np.linalg.det(v @ u.T))
    # det = -1 is a reflection, not a rotation (with three points always possible): flip the axis of
    # the smallest singular value, which for coplanar points is the plane's normal.
    r = v @ np.diag([1.0, 1.0, d if d != 0 else 1.0]) @ u.T
    t = dc - r @ oc
    return r, t


def homogeneous(r: F64, t: F64) -> F64:
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, t
    return out


def in_tcp(t_c: F64, t_tcp_c: F64) -> F64:
    """T_TCP = T^c_TCP · T_c (3.20); ``t_tcp_c`` is the camera's pose on the flange (3.21: often [I | t])."""
    return np.asarray(t_tcp_c, np.float64) @ np.asarray(t_c, np.float64)


def ur_pose(metres_degrees: Sequence[float]) -> F64:
    """A pose as the flags and the config file spell it (x, y, z in metres, a rotation vector in degrees)
    as the UR pose vector (radians)."""
    v = np.array(metres_degrees, np.float64)
    v[3:] = np.radians(v[3:])
    return v


def pose_matrix(pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 4x4 transform of a UR pose vector [x, y, z, rx, ry, rz] (m, axis-angle rad)."""
    p = np.asarray(pose, np.float64)
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(p[3:].reshape(3, 1))[0]
    out[:3, 3] = p[:3]
    return out


def pose_vector(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """The UR pose vector of a 4x4 transform."""
    rv = cv2.Rodrigues(np.asarray(t[:3, :3], np.float64))[0].ravel()
    return np.concatenate([t[:3, 3], rv])


def rotation_angle_deg(r: F64) -> float:
    """The angle of rotation ``r``, degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))


def pose_distance(a: F64, b: F64) -> tuple[float, float]:
    """How far apart two UR pose vectors are: millimetres between the positions, degrees between the
    orientations."""
    rot = pose_matrix(a)[:3, :3] @ pose_matrix(b)[:3, :3].T
    return float(np.linalg.norm(np.asarray(a)[:3] - np.asarray(b)[:3]) * 1000), rotation_angle_deg(rot)


@dataclass(frozen=True)
class NoiseStats:
    """How far poses from noisy points land from the truth, over many trials."""

    trials: int
    rotation_deg_mean: float
    rotation_deg_p95: float
    translation_mm_mean: float
    translation_mm_p95: float


def noise_stats(
    p_o: F64,
    r_true: F64,
    t_true: F64,
    *,
    depth_m: float,
    focal_px: float,
    baseline_m: float,
    pixel_sigma: float = 0.5,
    trials: int = 1000,
    seed: int = 1,
) -> NoiseStats:
    """Error statistics of :func:`kabsch` when each observed point comes from a stereo pair with
    ``pixel_sigma`` pixels of noise: lateral error depth/f·sigma per axis, depth error (3.10)
    Z²/(B f)·sigma·√2."""
    rng = np.random.default_rng(seed)
    po = np.asarray(p_o, np.float64)
    pd = po @ r_true.T + t_true
    lateral = depth_m / focal_px * pixel_sigma
    along = depth_m**2 / (baseline_m * focal_px) * pixel_sigma * np.sqrt(2)
    rot, trans = [], []
    for _ in range(trials):
        noisy = po + rng.normal(0.0, 1.0, po.shape) * np.array([lateral, lateral, along])
        r, t = kabsch(noisy, pd)
        rot.append(rotation_angle_deg(r @ r_true.T))
        trans.append(float(np.linalg.norm(t - t_true)) * 1000)
    return NoiseStats(
        trials,
        float(np.mean(rot)),
        float(np.percentile(rot, 95)),
        float(np.mean(trans)),
        float(np.percentile(trans, 95)),
    )
