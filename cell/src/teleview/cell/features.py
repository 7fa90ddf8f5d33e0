"""Three feature points of the recognised target (seed 001 §3.3 needs three; this module says which).

The rule, chosen so that the same three physical points come out of every view of a flat target:

1. The target's plane from the disparity over its mask (3.9): a plane's disparity is affine in the pixel,
   fitted to the block-matching disparities and then refined on the image intensities (block matching
   alone cannot see a tilt of a fraction of a pixel across the target).
2. Its outline: the convex hull of the mask (robust to a notch where the pattern touched the edge),
   each vertex's line of sight met with that plane — the outline as it is on the target, free of
   perspective.
3. From that polygon's area moments: its centroid g, its long axis e1 and the normal n towards the camera.
   e1 is signed to point along the camera's +x (right in the image), so the rule holds for a rotation about
   the line of sight of up to ±90° from the taught view; e2 = n cross e1.
4. The points: g, g + s·e1, g + s·e2 with s = ``spread_m``.

Pixel noise on the outline averages out over the hull and the plane over thousands of pixels, so the
points are far steadier than three picked pixels would be. A target without a long axis (a square, a
disc) has no stable e1: :class:`FeatureError` says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.cell.perception import Image
from teleview.cell.stereo import Intrinsics

F64 = NDArray[np.float64]
Mask = NDArray[np.bool_]
MAX_PLANE_RMS_PX = 3.0  # block matching on a textured plane: 0.15 px, 1-2 px in dim light; guesses: tens


class FeatureError(ValueError):
    """No three points follow from this view; the message says why."""


@dataclass(frozen=True)
class TargetPlane:
    """The target's plane, p·X = 1 in the left camera's frame (X in metres); ``rms_px``: how far the
    block-matching disparities lay from it."""

    p: F64
    rms_px: float
    used: int

    @property
    def normal(self) -> F64:
        """Unit normal, towards the camera."""
        return np.asarray(-self.p / np.linalg.norm(self.p), np.float64)

    @property
    def distance_m(self) -> float:
        return float(1.0 / np.linalg.norm(self.p))

    def meet(self, rays: F64) -> F64:
        """Where lines of sight (N, 3) from the camera centre meet the plane."""
        along = rays @ self.p
        if np.any(along <= 1e-9):
            raise FeatureError("the target is seen edge-on or from behind")
        return np.asarray(rays / along[:, None], np.float64)


def _design(xs: NDArray[np.intp], ys: NDArray[np.intp], cam: Intrinsics) -> F64:
    return np.stack([xs - cam.cx, ys - cam.cy, np.ones(len(xs))], axis=1).astype(np.float64)


def disparity_plane(
    mask: Mask, disparity_px: NDArray[np.float32], cam: Intrinsics, *, min_points: int = 200
) -> tuple[F64, float, int]:
    """A plane's disparity is affine in the pixel, d = a·(u - cx) + b·(v - cy) + c, in a rectified pair:
    (a, b, c) by least squares over the mask's disparities, refitted without those more than 3 sigma off;
    with the rms and how many were kept."""
    ys, xs = np.nonzero(mask & np.isfinite(disparity_px))
    if len(xs) < min_points:
        raise FeatureError(f"only {len(xs)} target pixels with a disparity (need {min_points})")
    matched = len(xs) / max(1, int(mask.sum()))
    if matched < 0.5:
        # A textured target matches nearly everywhere within the search range; a few scattered matches
        # are block matching's guesses outside it.
        raise FeatureError(f"only {matched:.0%} of the target matched: is it within the disparity ranges?")
    a, d = _design(xs, ys, cam), disparity_px[ys, xs].astype(np.float64)
    keep = np.ones(len(d), bool)
    for _ in range(3):
        coef = np.linalg.lstsq(a[keep], d[keep], rcond=None)[0]
        residual = d - a @ coef
        rms = float(np.std(residual[keep]))
        keep = np.abs(residual) < 3 * max(rms, 1e-3)
    if keep.sum() < 0.6 * len(d) or rms > MAX_PLANE_RMS_PX:
        raise FeatureError(
            f"the target's disparities do not lie on one plane ({keep.sum()} of {len(d)}, rms {rms:.2f} px)"
        )
    return np.asarray(coef, np.float64), rms, int(keep.sum())


def refine(left: Image, right: Image, mask: Mask, coef: F64, cam: Intrinsics, *, iterations: int = 10) -> F64:
    """Block matching's disparity moves in 1/16 px steps and locks to whole pixels, and a target's tilt is
    a fraction of a pixel across it; so (a, b, c) are refined on the intensities themselves: Gauss-Newton
    on Σ (R(u - d(u, v), v) - L(u, v))² over the mask (eroded off its edge), d affine as above."""
    grey_l = cv2.GaussianBlur(cv2.cvtColor(left, cv2.COLOR_BGR2GRAY).astype(np.float32), (3, 3), 0)
    grey_r = np.asarray(
        cv2.GaussianBlur(cv2.cvtColor(right, cv2.COLOR_BGR2GRAY).astype(np.float32), (3, 3), 0), np.float32
    )
    grad_r = np.asarray(cv2.Sobel(grey_r, cv2.CV_32F, 1, 0, ksize=3) / 8, np.float32)
    inner = cv2.erode(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    ys, xs = np.nonzero(inner)
    if len(xs) < 200:
        return coef
    a = _design(xs, ys, cam)
    observed = grey_l[ys, xs].astype(np.float64)
    c = np.asarray(coef, np.float64).copy()
    for _ in range(iterations):
        col = np.asarray(xs - a @ c, np.float64)
        seen, slope = _sample(grey_r, col, ys), _sample(grad_r, col, ys)
        step = np.linalg.lstsq(-slope[:, None] * a, observed - seen, rcond=None)[0]
        c += step
        if abs(step[2]) < 1e-4:
            break
    return c


def _sample(image: NDArray[np.float32], xs: F64, ys: NDArray[np.intp]) -> F64:
    """``image`` at the points (xs, ys), bilinearly. cv2.remap takes maps of at most 32767 columns, so the
    points go in as rows of 1024."""
    n = len(xs)
    rows = -(-n // 1024)
    map_x = np.zeros(rows * 1024, np.float32)
    map_y = np.zeros(rows * 1024, np.float32)
    map_x[:n], map_y[:n] = xs, ys
    out = cv2.remap(image, map_x.reshape(rows, 1024), map_y.reshape(rows, 1024), cv2.INTER_LINEAR)
    return np.asarray(out.ravel()[:n], np.float64)


def plane_of(coef: F64, cam: Intrinsics) -> F64:
    """p of the plane p·X = 1 whose disparity is ``coef``: d = B (p_x u' + p_y v' + p_z f)."""
    a, b, c = coef
    return np.array([a, b, c / cam.focal_px]) / cam.baseline_m


def outline(mask: Mask, plane: TargetPlane, cam: Intrinsics) -> F64:
    """The convex hull of the mask, each vertex's line of sight met with the plane: (M, 3), in order."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise FeatureError("the target's mask is empty")
    hull = cv2.convexHull(max(contours, key=cv2.contourArea))[:, 0, :].astype(np.float64)
    rays = np.stack(
        [(hull[:, 0] - cam.cx) / cam.focal_px, (hull[:, 1] - cam.cy) / cam.focal_px, np.ones(len(hull))], 1
    )
    return plane.meet(rays)


def _moments(q: F64) -> tuple[float, F64, F64]:
    """Area, centroid and covariance (second central moments / area) of a simple polygon (M, 2)."""
    x, y = q[:, 0], q[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    if abs(area) < 1e-12:
        raise FeatureError("the target's outline has no area")
    gx, gy = ((x + x1) * cross).sum() / (6 * area), ((y + y1) * cross).sum() / (6 * area)
    sxx = ((x * x + x * x1 + x1 * x1) * cross).sum() / (12 * area) - gx * gx
    syy = ((y * y + y * y1 + y1 * y1) * cross).sum() / (12 * area) - gy * gy
    sxy = ((x * y1 + 2 * x * y + 2 * x1 * y1 + x1 * y) * cross).sum() / (24 * area) - gx * gy
    return abs(area), np.array([gx, gy]), np.array([[sxx, sxy], [sxy, syy]])


@dataclass(frozen=True)
class TargetPoints:
    points: F64  # (3, 3): g, g + s e1, g + s e2 in the left camera's frame, metres
    area_m2: float
    plane: TargetPlane


def three_points(
    left: Image,
    right: Image,
    mask: Mask,
    disparity_px: NDArray[np.float32],
    cam: Intrinsics,
    *,
    spread_m: float = 0.02,
) -> TargetPoints:
    """The module's rule, for one view."""
    coef, rms, used = disparity_plane(mask, disparity_px, cam)
    plane = TargetPlane(plane_of(refine(left, right, mask, coef, cam), cam), rms, used)
    poly = outline(mask, plane, cam)
    n = plane.normal
    a = np.cross(n, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    centre = poly.mean(axis=0)
    rel = poly - centre
    area, g2, cov = _moments(np.stack([rel @ a, rel @ b], axis=1))
    values, vectors = np.linalg.eigh(cov)
    if values[1] < 1.1 * values[0]:
        raise FeatureError("the target has no long axis: its outline is as wide one way as the other")
    e1 = vectors[0, 1] * a + vectors[1, 1] * b
    if e1[0] < 0:
        e1 = -e1
    e2 = np.cross(n, e1)
    g = centre + g2[0] * a + g2[1] * b
    return TargetPoints(np.array([g, g + spread_m * e1, g + spread_m * e2]), float(area), plane)
