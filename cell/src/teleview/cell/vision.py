"""The image front end of the servo loop: a stereo pair in, the TCP pose it implies out.

Per pair (seed 001, chapters 2-3): the target's mask in the left image (edge segmentation, colour
descriptor, online correction; :mod:`perception`), disparity over the mask's neighbourhood only (two
ranges combined, 3.13), three feature points by :mod:`features`' rule, the transform T_c that brings
them onto the taught ones (Kabsch, 3.15-3.19), and from it the TCP pose:

    T_TCP = T_desired · M · T_c · M⁻¹

where M is the left camera's pose on the TCP (3.20-3.21) and T_desired the TCP pose at which the
desired points were taught. T_c = I (the taught view) gives T_desired whatever M is, so an error in the
mount only changes how the loop approaches the goal, not where it ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from teleview.cell.features import FeatureError, TargetPoints, three_points
from teleview.cell.perception import Descriptor, Image, Mask, Recogniser, TeachFile, segments
from teleview.cell.pose import PoseError, kabsch, pose_distance, pose_matrix, pose_vector
from teleview.cell.stereo import Intrinsics, Rectifier, StereoError, disparity
from teleview.common.config import load_yaml

F64 = NDArray[np.float64]
# Block matching's two disparity ranges (3.13), from the pair's geometry: the first covers the working
# distance, 250-750 mm (64-191 px with seed 001's 30 mm baseline and 1600 px: 400 mm = 120 px in its
# middle), the second the nearer half of it and beyond (128-255 px: 190-375 mm) for what the first
# missed. A range boundary inside the working distance would let the first range's wrong matches stand.
WORKING_M = (0.25, 0.75)


def disparity_ranges(cam: Intrinsics) -> tuple[tuple[int, int], tuple[int, int]]:
    fb = cam.focal_px * cam.baseline_m
    lo = int(fb / WORKING_M[1])
    count = 16 * math.ceil((fb / WORKING_M[0] - lo) / 16)
    return (lo, count), (lo + count // 2, count)


BLOCK = 15


class TeachError(ValueError):
    """A teach file or a teaching view that cannot be used; the message says which and why."""


@dataclass(frozen=True)
class Taught:
    """What the teaching stage stored: the reference descriptors, the desired points (left camera frame,
    m) and the TCP pose they were taught at (UR vector), when known."""

    recogniser: Recogniser
    desired_points: F64 | None
    desired_tcp: F64 | None
    image_size: tuple[int, int] = (1280, 960)  # the left image's, width and height

    @classmethod
    def load(cls, path: str | Path) -> Taught:
        """A teach file; :class:`~teleview.common.config.ConfigError` naming the file and key."""
        raw = load_yaml(path, TeachFile)
        points = None if raw.desired_points is None else np.array(raw.desired_points, np.float64)
        goal = None if raw.desired_tcp is None else np.array(raw.desired_tcp, np.float64)
        return cls(Recogniser.of(raw), points, goal, raw.image_size)


def target_disparity(
    left: Image, right: Image, mask: Mask, ranges: tuple[tuple[int, int], ...]
) -> NDArray[np.float32]:
    """Disparity (pixels, NaN where none) over the mask's bounding box only, as a full-size image: the
    crop reaches left by the largest disparity searched, so every target pixel can be matched."""
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    reach = max(lo + n for lo, n in ranges) + BLOCK
    x0, x1 = max(0, int(xs.min()) - reach), min(w, int(xs.max()) + BLOCK + 1)
    y0, y1 = max(0, int(ys.min()) - BLOCK), min(h, int(ys.max()) + BLOCK + 1)
    out = np.full((h, w), np.nan, np.float32)
    out[y0:y1, x0:x1] = disparity(left[y0:y1, x0:x1], right[y0:y1, x0:x1], ranges=ranges, block=BLOCK)
    return out


def locate(left: Image, right: Image, mask: Mask, cam: Intrinsics) -> TargetPoints:
    """The three feature points of the target under ``mask`` in a rectified pair."""
    disp = target_disparity(left, right, mask, disparity_ranges(cam))
    return three_points(left, right, mask, disp, cam)


@dataclass(frozen=True)
class Measurement:
    pose: F64 | None  # the TCP pose implied (UR vector), or None
    reason: str | None  # why there is no pose
    points: F64 | None = None  # the three feature points found, left camera frame


class StereoVision:
    """Measures the TCP pose from pairs; one instance per loop (the recogniser follows the light)."""

    def __init__(
        self,
        taught: Taught,
        camera: Intrinsics | Rectifier,
        *,
        mount: F64,
        desired_tcp: F64,
    ) -> None:
        if taught.desired_points is None:
            raise TeachError("the teach file has no desired_points: teach from a stereo pair")
        self.recogniser = taught.recogniser
        self.desired_points = taught.desired_points
        self.camera = camera
        self.mount = np.asarray(mount, np.float64)
        self.desired = pose_matrix(np.asarray(desired_tcp, np.float64))
        self.size = taught.image_size

    def measure(self, left: Image, right: Image) -> Measurement:
        """The TCP pose this pair implies, or why there is none (the reason is short and stable, for logs
        and the servo state)."""
        w, h = left.shape[1], left.shape[0]
        if (w, h) != self.size:
            return Measurement(
                None, f"the pair is {w}x{h} per camera, taught at {self.size[0]}x{self.size[1]}"
            )
        if isinstance(self.camera, Rectifier):
            try:
                left, right = self.camera(left, right)
            except StereoError as exc:
                return Measurement(None, str(exc))
            cam = self.camera.intrinsics
        else:
            cam = self.camera
        mask = self.recogniser.find(left)
        if mask is None:
            return Measurement(None, "target not found")
        try:
            found = locate(left, right, mask, cam)
            r, t = kabsch(found.points, self.desired_points)
        except (FeatureError, PoseError, StereoError) as exc:
            return Measurement(None, str(exc))
        t_c = np.eye(4)
        t_c[:3, :3], t_c[:3, 3] = r, t
        tcp = self.desired @ self.mount @ t_c @ np.linalg.inv(self.mount)
        return Measurement(pose_vector(tcp), None, found.points)


def teach(
    left: Image,
    right: Image | None,
    at: tuple[int, int],
    camera: Intrinsics | Rectifier | None,
    *,
    t_color: float = 0.15,
    t_sigma: float = 0.65,
) -> tuple[Recogniser, Mask, F64 | None]:
    """The teaching stage on one view: the segment under pixel ``at`` becomes the reference; with a right
    image (and the pair's geometry) its three feature points become the desired points."""
    if isinstance(camera, Rectifier) and right is not None:
        left, right = camera(left, right)
    x, y = at
    if not (0 <= x < left.shape[1] and 0 <= y < left.shape[0]):
        raise TeachError(f"pixel {x},{y} is outside the {left.shape[1]}x{left.shape[0]} image")
    mask = next((m for m in segments(left) if m[y, x]), None)
    if mask is None:
        raise TeachError(f"no segment closed by edges contains pixel {x},{y}")
    rec = Recogniser(Descriptor.of(left, mask), t_color, t_sigma)
    if right is None or camera is None:
        return rec, mask, None
    cam = camera.intrinsics if isinstance(camera, Rectifier) else camera
    try:
        found = locate(left, right, mask, cam)
    except (FeatureError, StereoError) as exc:
        raise TeachError(f"the taught target gives no feature points: {exc}") from exc
    return rec, mask, found.points


class JumpGate:
    """Refuses a pose that moved further from the previous pair's than the arm can move in the time
    between their captures (twice its speed limits, plus 10 mm and 2° for noise): one bad measurement
    must not become a TCP command. Two pairs in a row that agree are taken, so a target that really
    moved is followed one pair later."""

    def __init__(self, speed_m_s: float, angular_rad_s: float) -> None:
        self.speed, self.angular = speed_m_s, angular_rad_s
        self._last: tuple[F64, int] | None = None

    def admit(self, pose: F64, capture_ns: int) -> str | None:
        """None if ``pose`` may be used, else why not."""
        last, self._last = self._last, (np.asarray(pose, np.float64), capture_ns)
        if last is None:
            return None
        dt = max(0.0, (capture_ns - last[1]) / 1e9)
        moved_mm, turned_deg = pose_distance(pose, last[0])
        reach_mm = 2 * self.speed * dt * 1000 + 10
        reach_deg = np.degrees(2 * self.angular * dt) + 2
        if moved_mm > reach_mm or turned_deg > reach_deg:
            return (
                f"the pose jumped {moved_mm:.0f} mm / {turned_deg:.1f}° in {dt:.2f} s: "
                "more than the arm can move"
            )
        return None
