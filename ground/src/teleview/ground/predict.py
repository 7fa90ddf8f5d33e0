"""Prediction geometry (design §4): the PTZ homography, the direct omni map, and coarse-grid helpers.

``G = K(z_T) R_wp(T)^T R_wp(t_c) K(z_c)^-1`` moves captured PTZ pixels to where they appear at display
time T (a rotation about the camera centre). For the omni fill, each output pixel's ray is cast into the
world, met with the inspection plane (or taken as a direction when the plane is at infinity), expressed
in the omni frame at its capture time and projected through the fisheye model, with no undistortion step.
Both are evaluated on a coarse grid of output pixels and upsampled, so per-pixel work is OpenCV's.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import DualFisheye, KannalaBrandt, homogeneous
from teleview.common.geometry import Mat3

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]


@dataclass(frozen=True)
class InspectionPlane:
    """The plane ``normal . X = distance_m`` (world frame) that omni rays meet; ``inf`` is pure rotation."""

    normal: tuple[float, float, float] = (1.0, 0.0, 0.0)
    distance_m: float = math.inf

    def __post_init__(self) -> None:
        if not (self.distance_m > 0):
            raise ValueError(f"inspection plane distance must be positive (or inf), got {self.distance_m}")
        if not np.isclose(np.linalg.norm(self.normal), 1.0, atol=1e-6):
            raise ValueError(f"inspection plane normal must be a unit vector, got {self.normal}")

    @property
    def at_infinity(self) -> bool:
        return math.isinf(self.distance_m)


def ptz_homography(
    k_out: F64,
    r_wp_display: Mat3,
    r_wp_capture: Mat3,
    k_capture: F64,
    *,
    centres: tuple[F64, F64] | None = None,
    plane: InspectionPlane | None = None,
) -> F64:
    """Homography from captured PTZ pixels to their place in the view at display time.

    With the PTZ's centres at capture and at display (``centres``, world, m) and a ``plane`` at a finite
    distance, it is the plane-induced one, ``K_out R_dᵀ (I - t nᵀ / d) R_c K_cap⁻¹`` for the centre's
    motion ``t`` and the plane's distance ``d`` from the capture centre: exact for points on the plane, and
    the rotation alone as ``d`` goes to infinity or ``t`` to zero."""
    middle = np.eye(3)
    if centres is not None and plane is not None and not plane.at_infinity:
        capture, display = (np.asarray(c, np.float64) for c in centres)
        n = np.asarray(plane.normal, np.float64)
        depth = plane.distance_m - float(n @ capture)
        if not depth > 0:
            raise ValueError(
                f"the PTZ's capture centre is not in front of the inspection plane ({depth:.3f} m)"
            )
        middle = middle - np.outer(display - capture, n) / depth
    return np.asarray(k_out @ r_wp_display.T @ middle @ r_wp_capture @ np.linalg.inv(k_capture))


def apply_homography(h: NDArray[np.floating[Any]], pixels: F64) -> tuple[F64, NDArray[np.bool_]]:
    """Map ``pixels`` (..., 2) through ``h``; also whether each maps from in front of the camera (w > 0).

    Where it does not, the mapped value is meaningless (but finite): callers mask it with the flag."""
    h = np.asarray(h, np.float64)
    front = pixels[..., 0] * h[2, 0] + pixels[..., 1] * h[2, 1] + h[2, 2] > 1e-12
    flat = np.ascontiguousarray(pixels, np.float64).reshape(-1, 1, 2)
    mapped = cv2.perspectiveTransform(flat, h)  # one C loop, 5x numpy's matrix product on a grid
    return np.asarray(mapped, np.float64).reshape(pixels.shape), np.asarray(front)


def edge_distances(pixels: F64, width: int, height: int) -> F64:
    """Signed distances (4, ...) from ``pixels`` to the left, right, top and bottom edges of an image."""
    x, y = pixels[..., 0], pixels[..., 1]
    return np.stack([x + 0.5, width - 0.5 - x, y + 0.5, height - 0.5 - y])


def border_distance(pixels: F64, width: int, height: int) -> F64:
    """Signed distance in pixels from ``pixels`` to the nearest edge of a ``width`` x ``height`` image."""
    return np.asarray(edge_distances(pixels, width, height).min(axis=0))


def visible_edges(
    g: F64, capture: tuple[int, int], output: tuple[int, int], samples: int = 33
) -> NDArray[np.bool_]:
    """Which edges (left, right, top, bottom) of a captured frame, moved by ``g``, show inside the output.

    A seam is feathered only along these: where the frame's edge lies beyond the output there is nothing
    to hide, and the PTZ content should reach the output's border.
    """
    mapped, front = apply_homography(g, _edge_samples(*capture, samples))
    inside = front & (border_distance(mapped, output[0], output[1]) > 1.0)
    return np.asarray(inside.any(axis=1))


@functools.lru_cache(maxsize=8)
def _edge_samples(cw: int, ch: int, samples: int) -> F64:
    """``samples`` points along each edge (left, right, top, bottom) of a ``cw`` x ``ch`` frame."""
    xs = np.linspace(-0.5, cw - 0.5, samples)
    ys = np.linspace(-0.5, ch - 0.5, samples)
    edges = np.stack(
        [
            np.stack([np.full(samples, -0.5), ys], axis=-1),
            np.stack([np.full(samples, cw - 0.5), ys], axis=-1),
            np.stack([xs, np.full(samples, -0.5)], axis=-1),
            np.stack([xs, np.full(samples, ch - 0.5)], axis=-1),
        ]
    )
    edges.flags.writeable = False  # shared by every call
    return edges


def display_rays(k_out: F64, r_wp_display: Mat3, pixels: F64) -> F64:
    """World-frame rays through output ``pixels`` of the predicted PTZ view."""
    return np.asarray(homogeneous(pixels) @ (r_wp_display @ np.linalg.inv(k_out)).T)


def rays_in_omni(rays_w: F64, *, centre_p: F64, centre_o: F64, r_wo: Mat3, plane: InspectionPlane) -> F64:
    """Where world rays from the PTZ centre land, seen from the omni camera (vectors in {o})."""
    if plane.at_infinity:
        return np.asarray(rays_w @ r_wo)
    n = np.asarray(plane.normal, dtype=np.float64)
    denom = rays_w @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (plane.distance_m - float(n @ centre_p)) / denom
    hit = np.isfinite(s) & (s > 0)
    points = centre_p + rays_w * np.where(hit, s, 0.0)[..., None]
    through_plane = (points - centre_o) @ r_wo
    return np.asarray(np.where(hit[..., None], through_plane, rays_w @ r_wo))


def project_omni(
    model: DualFisheye | KannalaBrandt, rays_o: F64
) -> tuple[F64, NDArray[np.bool_], NDArray[np.int8]]:
    """Omni pixels, validity and lens index (0 for a single fisheye) of rays in {o}."""
    if isinstance(model, DualFisheye):
        return model.project(rays_o)
    uv, valid = model.project(rays_o)
    return uv, valid, np.zeros(valid.shape, np.int8)


def mixed_cells(lens: NDArray[np.int8]) -> NDArray[np.bool_]:
    """Grid cells whose corners fall on different fisheye lenses (a bilinear map is wrong inside them)."""
    a, b, c, d = lens[:-1, :-1], lens[:-1, 1:], lens[1:, :-1], lens[1:, 1:]
    return np.asarray((a != b) | (a != c) | (a != d))


Box = tuple[int, int, int, int]


def box_intersection(a: Box, b: Box) -> Box | None:
    """The overlap of two pixel boxes (x0, y0, x1, y1), end exclusive, or None."""
    x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    return (x0, y0, x1, y1) if x0 < x1 and y0 < y1 else None


def box_difference(outer: Box, inner: Box | None) -> list[Box]:
    """Up to four boxes covering ``outer`` minus ``inner`` (``inner`` lies within ``outer``)."""
    if inner is None:
        return [outer]
    ox0, oy0, ox1, oy1 = outer
    ix0, iy0, ix1, iy1 = inner
    parts = [(ox0, oy0, ox1, iy0), (ox0, iy1, ox1, oy1), (ox0, iy0, ix0, iy1), (ix1, iy0, ox1, iy1)]
    return [p for p in parts if p[0] < p[2] and p[1] < p[3]]
