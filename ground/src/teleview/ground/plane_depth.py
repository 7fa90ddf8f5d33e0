"""The inspection plane's distance from the PTZ's own motion: a plane sweep over two of its pictures.

When the vehicle moves, a wrong plane distance moves the predicted view by ``f t e / d`` (for motion ``t``
and a relative error ``e``): at 6 m and 0.5 m of drift a rangefinder 10 % off misplaces a 960-wide view
by 6 px. The same motion makes the distance measurable: two PTZ pictures taken a few tenths of a second
apart, from centres the positions give and at attitudes the attitude history gives, line up through the
plane-induced homography only at the plane's true distance. :func:`sweep_plane` warps the older picture
onto the newer at candidate distances around a prior (the rangefinder's, or the configured one), evenly
spaced in inverse depth (the parallax is linear in it), scores each by normalised cross-correlation over
the overlap, and refines the best by a parabola through its neighbours. A motion too small to show a
pixel of parallax across the sweep, or a score with no clear peak, gives no answer.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.geometry import Mat3
from teleview.common.images import Image
from teleview.ground.compositor import Motion
from teleview.ground.predict import InspectionPlane, apply_homography, ptz_homography

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

#: The sweep's working width (px): enough for sub-pixel parallax, cheap enough to run twice a second.
WORK_WIDTH = 480
#: The parallax between the sweep's nearest and farthest candidates must reach this (working px).
MIN_PARALLAX_PX = 2.0
#: A picture's attitude for the sweep is the mean of the IMU's samples this near its capture (ns).
ATTITUDE_SMOOTH_NS = 25_000_000
#: A sweep within this fraction of its prior agrees with it (the attitudes' noise makes the sweep's
#: own error about 1-1.5 % at 0.5 m of motion and 6 m): the prior stands.
AGREE = 0.02
#: Candidates of the fine sweep, between the coarse best's neighbours.
FINE_STEPS = 9
#: The best candidate's correlation must beat the sweep's worst by this much to count as a peak.
MIN_PEAK = 0.02


@dataclass(frozen=True)
class PlaneFit:
    """The plane's distance from the newer picture's centre (m), the correlation there, and the parallax
    the sweep spanned (working px)."""

    distance_m: float
    score: float
    parallax_px: float


@dataclass(frozen=True)
class SweepPicture:
    """One PTZ picture for the sweep: the image, its intrinsics, the optical frame's rotation in the
    world, and the camera's centre (world, m)."""

    image: Image
    k: F64
    r_wo: Mat3
    centre: F64


def _grey(picture: SweepPicture, width: int) -> tuple[F32, F64]:
    scale = width / picture.image.shape[1]
    height = max(8, round(picture.image.shape[0] * scale))
    grey = cv2.cvtColor(picture.image, cv2.COLOR_BGR2GRAY) if picture.image.ndim == 3 else picture.image
    small = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32)
    k = np.diag([scale, scale, 1.0]) @ picture.k
    return small, k


def _ncc(a: F32, b: F32, mask: NDArray[np.bool_]) -> float:
    x, y = a[mask].astype(np.float64), b[mask].astype(np.float64)
    if x.size < 100:
        return -1.0
    x -= x.mean()
    y -= y.mean()
    den = float(np.sqrt((x * x).sum() * (y * y).sum()))
    return float((x * y).sum() / den) if den > 0 else -1.0


def sweep_plane(
    older: SweepPicture,
    newer: SweepPicture,
    prior: InspectionPlane,
    *,
    span: float = 0.5,
    steps: int = 21,
    width: int = WORK_WIDTH,
) -> PlaneFit | None:
    """The plane's distance from ``newer``'s centre, searched within ``prior`` ±``span`` (a fraction;
    ``prior``'s distance is from ``newer``'s centre too); None when the motion between the pictures shows
    too little parallax, or the correlation has no clear peak."""
    if prior.at_infinity:
        raise ValueError("the sweep needs a prior plane at a finite distance")
    if not 0 < span < 1 or steps < 5:
        raise ValueError(f"span must be in (0, 1) and steps >= 5, got {span} and {steps}")
    a, k_a = _grey(older, width)
    b, k_b = _grey(newer, width)
    h, w = b.shape
    inverse = np.linspace(1.0 / (prior.distance_m * (1 + span)), 1.0 / (prior.distance_m * (1 - span)), steps)
    normal = prior.normal
    centres = (np.asarray(older.centre, np.float64) - newer.centre, np.zeros(3))

    def homography(distance: float) -> F64:
        plane = InspectionPlane(normal=normal, distance_m=distance)
        return ptz_homography(k_b, newer.r_wo, older.r_wo, k_a, centres=centres, plane=plane)

    middle = np.array([[w / 2, h / 2]], np.float64)
    ends = [apply_homography(np.linalg.inv(homography(1.0 / inv)), middle)[0][0] for inv in inverse[[0, -1]]]
    parallax = float(np.linalg.norm(ends[0] - ends[1]))
    if parallax < MIN_PARALLAX_PX:
        return None
    ones = np.ones_like(a)

    def score(inv: float) -> float:
        g = homography(1.0 / inv)
        warped = np.asarray(cv2.warpPerspective(a, g, (w, h), flags=cv2.INTER_LINEAR), np.float32)
        cover = cv2.warpPerspective(ones, g, (w, h), flags=cv2.INTER_NEAREST)
        return _ncc(warped, b, cv2.erode(cover, np.ones((5, 5), np.uint8)) > 0.5)

    s = np.array([score(inv) for inv in inverse])
    best = int(np.argmax(s))
    if s[best] - s.min() < MIN_PEAK or best in (0, steps - 1):
        return None
    # Then finely, between the best's neighbours, and a parabola through the finest peak.
    fine = np.linspace(inverse[best - 1], inverse[best + 1], FINE_STEPS)
    f = np.array([score(inv) for inv in fine])
    top = min(max(int(np.argmax(f)), 1), FINE_STEPS - 2)
    y0, y1, y2 = f[top - 1], f[top], f[top + 1]
    curve = y0 - 2 * y1 + y2
    offset = 0.5 * (y0 - y2) / curve if curve < 0 else 0.0
    return PlaneFit(1.0 / (fine[top] + offset * (fine[1] - fine[0])), float(y1), parallax)


def sweep_planes(
    olders: Sequence[SweepPicture], newer: SweepPicture, prior: InspectionPlane, *, width: int = WORK_WIDTH
) -> PlaneFit | None:
    """:func:`sweep_plane` between ``newer`` and each of ``olders``, their inverse depths averaged,
    weighted by the parallax each spans (the attitudes' noise averages out); None when no pair fits."""
    fits = [f for f in (sweep_plane(older, newer, prior, width=width) for older in olders) if f is not None]
    if not fits:
        return None
    weights = np.array([f.parallax_px for f in fits])
    inverse = float(np.average([1.0 / f.distance_m for f in fits], weights=weights))
    return PlaneFit(1.0 / inverse, float(np.mean([f.score for f in fits])), float(weights.max()))


def refine_motion(
    motion: Motion, olders: Sequence[SweepPicture], newer: SweepPicture
) -> tuple[Motion, PlaneFit | None]:
    """``motion`` with its plane's distance measured by :func:`sweep_planes` around its own; the
    pictures' centres are from the PTZ's centre at display time,
    as ``motion``'s are. Unchanged when no pair fits, or the fit agrees with the prior within
    :data:`AGREE`."""
    if motion.plane is None or motion.plane.at_infinity:
        return motion, None
    n = np.asarray(motion.plane.normal, np.float64)
    ahead = float(n @ newer.centre)  # the plane is nearer the newer picture's centre by this much
    prior = InspectionPlane(normal=motion.plane.normal, distance_m=motion.plane.distance_m - ahead)
    fit = sweep_planes(olders, newer, prior)
    if fit is None:
        return motion, None
    if abs(fit.distance_m - prior.distance_m) <= AGREE * prior.distance_m:
        return motion, fit  # they agree within what the sweep can tell: the reading stands
    plane = InspectionPlane(normal=motion.plane.normal, distance_m=fit.distance_m + ahead)
    return dataclasses.replace(motion, plane=plane), fit
