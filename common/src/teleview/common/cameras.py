"""Camera models: a zoom pinhole (the PTZ), Kannala-Brandt fisheye, and a dual-fisheye 360° camera.

Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0). Rays are in the camera's
optical frame (x right, y down, z forward). Arrays of points are shaped (..., 3) for rays and (..., 2)
for pixels, so the same functions serve a handful of points and a whole image grid.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
Mask = NDArray[np.bool_]


class ZoomOutOfRange(ValueError):
    """A focal length outside the lens's zoom range."""


def scale_intrinsics(k: F64, sx: float, sy: float) -> F64:
    """Intrinsics of the same camera imaged at another resolution (pixel centres kept consistent)."""
    out = k.copy()
    out[0, 0] *= sx
    out[0, 1] *= sx
    out[1, 1] *= sy
    out[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
    return out


@dataclass(frozen=True)
class ZoomStep:
    """A calibrated zoom step: the zoom as commanded (mm, the rig's ``zoom_mm``) and the intrinsics found
    there, in pixels of the native sensor."""

    zoom_mm: float
    fx: float
    fy: float
    cx: float
    cy: float


@dataclass(frozen=True)
class ZoomPinhole:
    """A pinhole camera whose focal length changes with zoom: intrinsics from the focal length and pixel
    size, or, once calibrated (``steps``), the focal length as a monotone fit of the zoom command
    (piecewise cubic through the steps, SciPy's PCHIP) and the principal point as it drifts between them."""

    width: int = 1920
    height: int = 1080
    pixel_size_um: float = 3.0
    focal_min_mm: float = 5.0
    focal_max_mm: float = 50.0
    steps: tuple[ZoomStep, ...] = ()

    def __post_init__(self) -> None:
        zooms = [s.zoom_mm for s in self.steps]
        if zooms and (len(zooms) < 2 or any(b <= a for a, b in itertools.pairwise(zooms))):
            raise ValueError(f"calibrated zoom steps must be two or more, increasing; got {zooms}")

    def check_focal(self, focal_mm: float) -> float:
        """Return ``focal_mm`` if the lens can reach it, else raise :class:`ZoomOutOfRange`."""
        if not math.isfinite(focal_mm) or not (
            self.focal_min_mm - 1e-9 <= focal_mm <= self.focal_max_mm + 1e-9
        ):
            raise ZoomOutOfRange(
                f"zoom {focal_mm!r} mm is outside the lens range {self.focal_min_mm}-{self.focal_max_mm} mm"
            )
        return float(focal_mm)

    @functools.cached_property
    def _fit(self) -> tuple[Any, tuple[F64, F64]]:
        from scipy.interpolate import PchipInterpolator  # noqa: PLC0415 - only a calibrated rig needs it

        zoom = np.array([s.zoom_mm for s in self.steps])
        table = np.array([[s.fx, s.fy, s.cx, s.cy] for s in self.steps])
        return PchipInterpolator(zoom, table[:, :2], extrapolate=True), (zoom, table[:, 2:])

    def _calibrated(self, focal_mm: float) -> tuple[float, float, float, float]:
        focal, (zoom, centres) = self._fit
        fx, fy = np.asarray(focal(focal_mm), np.float64)
        cx, cy = (float(np.interp(focal_mm, zoom, centres[:, i])) for i in (0, 1))
        return float(fx), float(fy), cx, cy

    def focal_px(self, focal_mm: float) -> float:
        """Focal length in pixels of the native sensor at ``focal_mm`` (its x focal when calibrated)."""
        if self.steps:
            return self._calibrated(self.check_focal(focal_mm))[0]
        return self.check_focal(focal_mm) * 1e-3 / (self.pixel_size_um * 1e-6)

    def intrinsics(self, focal_mm: float, size: tuple[int, int] | None = None) -> F64:
        """3x3 intrinsics at ``focal_mm``, for an image of ``size`` (width, height; default native)."""
        if self.steps:
            fx, fy, cx, cy = self._calibrated(self.check_focal(focal_mm))
        else:
            fx = fy = self.focal_px(focal_mm)
            cx, cy = (self.width - 1) / 2, (self.height - 1) / 2
        k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        if size is None or size == (self.width, self.height):
            return k
        return scale_intrinsics(k, size[0] / self.width, size[1] / self.height)

    def hfov_deg(self, focal_mm: float) -> float:
        """Horizontal field of view in degrees at ``focal_mm``."""
        return math.degrees(2 * math.atan(self.width / 2 / self.focal_px(focal_mm)))


def pixel_grid(width: int, height: int, step: int = 1) -> F64:
    """Pixel centres (x, y) of a ``width`` x ``height`` image every ``step`` pixels."""
    xs = np.arange(0, width + step - 1, step, dtype=np.float64)
    ys = np.arange(0, height + step - 1, step, dtype=np.float64)
    xs = np.minimum(xs, width - 1)
    ys = np.minimum(ys, height - 1)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx, gy], axis=-1)


def homogeneous(pixels: F64) -> F64:
    """``pixels`` (..., 2) with a third coordinate of 1."""
    return np.concatenate([pixels, np.ones((*pixels.shape[:-1], 1))], axis=-1)


def pinhole_rays(k: F64, pixels: F64) -> F64:
    """Rays (z = 1) through ``pixels`` of a pinhole camera with intrinsics ``k``."""
    return np.asarray(homogeneous(pixels) @ np.linalg.inv(k).T)


@dataclass(frozen=True)
class KannalaBrandt:
    """Kannala-Brandt (equidistant + 4 odd terms) fisheye, the model of ``cv2.fisheye``, without skew.

    ``max_theta_deg`` is the lens's half field of view; unlike ``cv2.fisheye`` the model handles rays at
    and beyond 90° from the axis, which a 190° lens sees.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    k: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    width: int = 1504
    height: int = 1504
    max_theta_deg: float = 95.0

    def __post_init__(self) -> None:
        if not (0 < self.max_theta_deg < 180):
            raise ValueError(f"max_theta_deg must be in (0, 180), got {self.max_theta_deg}")
        theta = np.linspace(0.0, math.radians(self.max_theta_deg), 512)
        if np.any(np.diff(self._distort(theta)) <= 0):
            raise ValueError(f"distortion k={self.k} is not monotonic up to {self.max_theta_deg}°")

    @property
    def matrix(self) -> F64:
        """The 3x3 intrinsics, as ``cv2.fisheye`` takes them."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> F64:
        """The 4 distortion coefficients, as ``cv2.fisheye`` takes them."""
        return np.array(self.k, dtype=np.float64).reshape(4, 1)

    def _distort(self, theta: F64) -> F64:
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        return np.asarray(theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))))

    def _undistort(self, theta_d: F64) -> F64:
        """Invert ``theta_d = theta (1 + k1 theta^2 + ...)`` by Newton's method."""
        k1, k2, k3, k4 = self.k
        theta = theta_d.copy()
        for _ in range(20):
            t2 = theta * theta
            f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            step = f / df
            theta -= step
            if float(np.max(np.abs(step), initial=0.0)) < 1e-14:
                break
        return theta

    def project(self, rays: F64) -> tuple[F64, Mask]:
        """Pixels of ``rays`` (..., 3) and whether each lies in the lens's field and on the image."""
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        r = np.hypot(x, y)
        theta = np.arctan2(r, z)
        theta_d = self._distort(theta)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(r > 1e-15, theta_d / np.where(r > 1e-15, r, 1.0), 0.0)
        u = self.fx * x * scale + self.cx
        v = self.fy * y * scale + self.cy
        uv = np.stack([u, v], axis=-1)
        valid = (
            (theta <= math.radians(self.max_theta_deg))
            & (u > -0.5)
            & (u < self.width - 0.5)
            & (v > -0.5)
            & (v < self.height - 0.5)
        )
        return uv, valid

    @property
    def theta_d_max(self) -> float:
        """The distorted angle of the field's rim: pixels farther from the centre (normalised) see nothing."""
        return float(self._distort(np.array([math.radians(self.max_theta_deg)]))[0])

    def field(self, width: int, height: int) -> Mask:
        """Which pixels of a ``width`` x ``height`` image lie in the lens's field: the validity
        :meth:`unproject` gives them, without unprojecting."""
        xd = (np.arange(width, dtype=np.float64)[None, :] - self.cx) / self.fx
        yd = (np.arange(height, dtype=np.float64)[:, None] - self.cy) / self.fy
        return np.asarray(np.hypot(xd, yd) <= self.theta_d_max)

    def unproject(self, pixels: F64) -> tuple[F64, Mask]:
        """Unit rays through ``pixels`` (..., 2) and whether each lies inside the lens's field."""
        xd = (pixels[..., 0] - self.cx) / self.fx
        yd = (pixels[..., 1] - self.cy) / self.fy
        theta_d = np.hypot(xd, yd)
        theta_d_max = self.theta_d_max
        theta = self._undistort(np.minimum(theta_d, theta_d_max))
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(theta_d > 1e-15, np.sin(theta) / np.where(theta_d > 1e-15, theta_d, 1.0), 1.0)
        rays = np.stack([xd * s, yd * s, np.cos(theta)], axis=-1)
        return rays, theta_d <= theta_d_max

    def scaled(self, s: float) -> KannalaBrandt:
        """The same lens imaged at ``s`` times the resolution."""
        return replace(
            self,
            fx=self.fx * s,
            fy=self.fy * s,
            cx=(self.cx + 0.5) * s - 0.5,
            cy=(self.cy + 0.5) * s - 0.5,
            width=round(self.width * s),
            height=round(self.height * s),
        )


#: The back lens looks the other way: rotated 180° about the omni frame's y axis.
R_OMNI_BACK: F64 = np.diag([-1.0, 1.0, -1.0])


def rotation_from_rotvec_deg(rotvec_deg: tuple[float, float, float]) -> F64:
    """The rotation matrix of a rotation vector given in degrees (Rodrigues' formula)."""
    v = np.radians(np.asarray(rotvec_deg, np.float64))
    angle = float(np.linalg.norm(v))
    if angle < 1e-15:
        return np.eye(3)
    x, y, z = v / angle
    cross = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.asarray(np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross)


@dataclass(frozen=True)
class DualFisheye:
    """Two fisheye lenses back to back in one image (left half: front lens, right half: back lens).

    The omni frame {o} is the front lens's optical frame; the back lens is rotated 180° about its y axis,
    then by ``back_tilt_deg`` (a rotation vector in degrees, in the back lens's frame: how far a real
    camera's back lens is from exactly behind the front). Each ray goes to the lens whose hemisphere
    holds it.
    """

    front: KannalaBrandt
    back: KannalaBrandt
    back_tilt_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @functools.cached_property
    def r_back(self) -> F64:
        """The back lens's optical frame in {o}: rays in {o} are ``r_back @`` rays in the back lens."""
        return np.asarray(R_OMNI_BACK @ rotation_from_rotvec_deg(self.back_tilt_deg))

    @property
    def width(self) -> int:
        return self.front.width + self.back.width

    @property
    def height(self) -> int:
        return max(self.front.height, self.back.height)

    def project(self, rays: F64) -> tuple[F64, Mask, NDArray[np.int8]]:
        """Pixels of ``rays`` (..., 3) in the combined image, validity, and lens index (0 front, 1 back)."""
        back = rays[..., 2] < 0
        if not back.any():  # a view ahead of the camera: the back lens sees none of it
            uv, ok = self.front.project(rays)
            return uv, ok, np.zeros(back.shape, np.int8)
        uv_f, ok_f = self.front.project(rays)
        uv_b, ok_b = self.back.project(rays @ self.r_back)
        uv_b[..., 0] += self.front.width
        uv = np.where(back[..., None], uv_b, uv_f)
        valid = np.where(back, ok_b, ok_f)
        return uv, valid, back.astype(np.int8)

    def unproject(self, pixels: F64) -> tuple[F64, Mask]:
        """Unit rays in {o} through ``pixels`` (..., 2) of the combined image, and validity."""
        back = pixels[..., 0] >= self.front.width - 0.5
        rays_f, ok_f = self.front.unproject(pixels)
        shifted = pixels.copy()
        shifted[..., 0] -= self.front.width
        rays_b, ok_b = self.back.unproject(shifted)
        rays = np.where(back[..., None], rays_b @ self.r_back.T, rays_f)
        return rays, np.where(back, ok_b, ok_f)

    def scaled(self, s: float) -> DualFisheye:
        """The same camera imaged at ``s`` times the resolution (for decoding at reduced scale)."""
        return DualFisheye(
            front=self.front.scaled(s), back=self.back.scaled(s), back_tilt_deg=self.back_tilt_deg
        )


def insta360_air_lens() -> KannalaBrandt:
    """One lens of seed 000's Insta360 Air: 1.0 mm focal length, 2.19 µm pixels, 1504x1504, ~190° field."""
    f = 1.0e-3 / 2.19e-6
    return KannalaBrandt(fx=f, fy=f, cx=751.5, cy=751.5, k=(-0.015, 0.002, 0.0, 0.0), max_theta_deg=95.0)
