"""Stereo depth for the servo camera pair (seed 001 §3.2): rectification from a calibration, block matching
over two disparity ranges combined (3.13), depth (3.9) and depth resolution (3.10).

Disparities are float32 pixels with NaN where no match was found; depth in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import msgspec
import numpy as np
from numpy.typing import NDArray

from teleview.common.config import load_yaml

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


class StereoError(ValueError):
    """Images or a calibration that cannot be used; the message names the file or the problem."""


Row = tuple[float, float, float]
Matrix = tuple[Row, Row, Row]


class CalibrationFile(msgspec.Struct, kw_only=True):
    """A stereo calibration as YAML: k1, k2 as 3x3 rows, distortion as OpenCV's coefficients, the right
    camera's rotation ``r`` and translation ``t`` (m) as OpenCV's stereo calibration gives them
    (x_right = r x_left + t: a right camera beside the left one has t = (-baseline, 0, 0)), the image size
    [width, height]."""

    k1: Matrix
    k2: Matrix
    t: Row
    size: tuple[int, int]
    d1: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    d2: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    r: Matrix = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class Calibration:
    """Both cameras' intrinsics and distortion, and the right camera's pose in the left's (R, t in m)."""

    k1: F64
    d1: F64
    k2: F64
    d2: F64
    r: F64
    t: F64
    size: tuple[int, int]  # width, height

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """A calibration file; :class:`~teleview.common.config.ConfigError` naming the file and key."""
        raw = load_yaml(path, CalibrationFile)
        return cls(
            k1=np.array(raw.k1, np.float64),
            d1=np.array(raw.d1, np.float64),
            k2=np.array(raw.k2, np.float64),
            d2=np.array(raw.d2, np.float64),
            r=np.array(raw.r, np.float64),
            t=np.array(raw.t, np.float64),
            size=raw.size,
        )

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.t))


@dataclass(frozen=True)
class Intrinsics:
    """A rectified pair's geometry: focal length and principal point (pixels) of both, and the baseline."""

    focal_px: float
    cx: float
    cy: float
    baseline_m: float

    @classmethod
    def ideal(cls, size: tuple[int, int], *, focal_px: float, baseline_m: float) -> Intrinsics:
        """A pair that needs no rectification, principal point at the image centre."""
        if focal_px <= 0 or baseline_m <= 0:
            raise StereoError(
                f"focal length and baseline must be positive, got {focal_px} px, {baseline_m} m"
            )
        return cls(focal_px, (size[0] - 1) / 2, (size[1] - 1) / 2, baseline_m)


class Rectifier:
    """Maps a raw pair to a rectified one (rows aligned), and gives the rectified focal length."""

    def __init__(self, cal: Calibration) -> None:
        r1, r2, p1, p2, _q, _, _ = cv2.stereoRectify(
            cal.k1,
            cal.d1.reshape(1, -1),
            cal.k2,
            cal.d2.reshape(1, -1),
            cal.size,
            cal.r,
            cal.t.reshape(3, 1),
            alpha=0,
        )
        self.maps = [
            cv2.initUndistortRectifyMap(k, d, rr, p, cal.size, cv2.CV_32FC1)
            for k, d, rr, p in ((cal.k1, cal.d1, r1, p1), (cal.k2, cal.d2, r2, p2))
        ]
        self.focal_px = float(p1[0, 0])
        self.baseline_m = cal.baseline_m
        self.size = cal.size
        self.intrinsics = Intrinsics(self.focal_px, float(p1[0, 2]), float(p1[1, 2]), cal.baseline_m)

    def __call__(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8]
    ) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        for name, img in (("left", left), ("right", right)):
            if (img.shape[1], img.shape[0]) != self.size:
                raise StereoError(
                    f"{name} image is {img.shape[1]}x{img.shape[0]}, the calibration {self.size}"
                )
        out = [
            np.asarray(cv2.remap(img, mx, my, cv2.INTER_LINEAR), np.uint8)
            for img, (mx, my) in zip((left, right), self.maps, strict=True)
        ]
        return out[0], out[1]


def _grey(img: NDArray[np.uint8]) -> NDArray[np.uint8]:
    return img if img.ndim == 2 else np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), np.uint8)


def match(
    left: NDArray[np.uint8], right: NDArray[np.uint8], *, min_disp: int, num_disp: int, block: int
) -> F32:
    """Block matching (OpenCV's StereoBM) over [min_disp, min_disp + num_disp): pixels, 0 where invalid."""
    if num_disp <= 0 or num_disp % 16:
        raise StereoError(f"the disparity range must be a positive multiple of 16, got {num_disp}")
    if block < 5 or block % 2 == 0:
        raise StereoError(f"the block size must be odd and at least 5, got {block}")
    bm = cv2.StereoBM.create(numDisparities=num_disp, blockSize=block)
    bm.setMinDisparity(min_disp)
    bm.setTextureThreshold(5)
    bm.setUniquenessRatio(5)
    raw = bm.compute(_grey(left), _grey(right)).astype(np.float32) / 16.0
    raw[raw < min_disp] = 0.0  # StereoBM marks failures with min_disp - 1
    return raw


def combine(d1: F32, d2: F32) -> F32:
    """D_tot = D1 where D1 found a match, else D2 (3.13): a second range fills what the first missed."""
    return np.where(d1 != 0, d1, d2).astype(np.float32)


def disparity(
    left: NDArray[np.uint8],
    right: NDArray[np.uint8],
    *,
    ranges: tuple[tuple[int, int], ...] = ((0, 128), (64, 192)),
    block: int = 15,
) -> F32:
    """Disparity in pixels of a rectified pair over two (or more) ranges combined; NaN where none matched."""
    if left.shape[:2] != right.shape[:2]:
        raise StereoError(f"left is {left.shape[1]}x{left.shape[0]}, right {right.shape[1]}x{right.shape[0]}")
    total: F32 | None = None
    for lo, n in ranges:
        d = match(left, right, min_disp=lo, num_disp=n, block=block)
        total = d if total is None else combine(total, d)
    assert total is not None
    out = total.copy()
    out[out <= 0] = np.nan
    return out


def depth_m(disparity_px: F32, *, baseline_m: float, focal_px: float) -> F32:
    """Depth = B f / (D μ) (3.9), with f/μ as the focal length in pixels; NaN where there is no disparity."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(baseline_m * focal_px / disparity_px, np.float32)


def depth_resolution_m(
    depth: float, *, baseline_m: float, focal_px: float, disparity_step_px: float = 1.0
) -> float:
    """ΔDepth = Depth² / (B f) · ΔD (3.10): the depth change of one disparity step at ``depth``."""
    return depth**2 / (baseline_m * focal_px) * disparity_step_px
