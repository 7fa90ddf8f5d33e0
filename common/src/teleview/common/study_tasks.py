"""The study's two tasks (seed 000 §VII.A, Fig. 11) on an inspection plane ahead of the rig, in the plane's
own coordinates (u right, v down, metres, origin straight ahead): the stepped line to track from left to
right with its desired (blue) and adequate (red) bands, and the bullseye to acquire with its desired and
adequate squares; the picture of each (the simulated scene's plane, or a print for a real one); where the
red dot (the display's centre ray) meets the plane; and each run's score.

Seed 000 gives no geometry: the sizes here are ours (``Protocol`` holds them), chosen so that each task
stays within ±25° of the rig's axis, where seed 000's stitching held."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from teleview.common.cameras import F64
from teleview.common.geometry import Quat, quat_to_matrix

WHITE, BLUE, RED, BLACK = (255, 255, 255), (220, 90, 20), (40, 40, 230), (30, 30, 30)  # BGR


@dataclass(frozen=True)
class TrackingTask:
    """A stepped line: ``levels[i]`` is its height (v, m) over the ``i``-th of equal stretches from
    ``-half_length_m`` to ``+half_length_m``; a band of ``desired_m`` and ``adequate_m`` either side."""

    levels: tuple[float, ...] = (0.0, -0.22, 0.08, -0.12, 0.2, 0.0)
    half_length_m: float = 1.1
    desired_m: float = 0.04
    adequate_m: float = 0.08
    desired_s: float = 45.0
    adequate_s: float = 90.0

    def corners(self) -> F64:
        """The line as a polyline (N, 2) of (u, v): each stretch level, joined by vertical steps."""
        edges = np.linspace(-self.half_length_m, self.half_length_m, len(self.levels) + 1)
        points = []
        for i, level in enumerate(self.levels):
            points += [(edges[i], level), (edges[i + 1], level)]
        return np.array(points, np.float64)

    def deviation(self, uv: F64) -> F64:
        """Each point's distance (m) from the line (its nearest segment)."""
        corners = self.corners()
        a, b = corners[:-1], corners[1:]
        ab = b - a
        rel = uv[:, None, :] - a[None, :, :]
        length2 = np.maximum(np.sum(ab**2, axis=-1), 1e-12)
        s = np.clip(np.sum(rel * ab[None], axis=-1) / length2, 0.0, 1.0)
        nearest = a[None] + s[..., None] * ab[None]
        return np.asarray(np.min(np.linalg.norm(uv[:, None, :] - nearest, axis=-1), axis=1), np.float64)

    def start(self) -> tuple[float, float]:
        """Where the red dot starts: the line's left end."""
        return -self.half_length_m, self.levels[0]

    def done(self, uv: F64) -> bool:
        """The dot has reached the line's right end."""
        return bool(uv[0] >= self.half_length_m)


@dataclass(frozen=True)
class AcquisitionTask:
    """A bullseye at the plane's origin: rings out to ``radius_m``, desired and adequate squares (half
    sides), ``dwell_s`` inside the desired square to count as acquired; the start offsets (m) put it at the
    bottom left or right of the picture."""

    radius_m: float = 0.15
    desired_m: float = 0.04
    adequate_m: float = 0.1
    dwell_s: float = 0.5
    start_offset_m: tuple[float, float] = (0.9, -0.45)
    desired_s: float = 15.0
    adequate_s: float = 20.0

    def start(self, side: str) -> tuple[float, float]:
        """The dot's start for the bullseye at the picture's bottom ``left`` or ``right``: up and across."""
        du, dv = self.start_offset_m
        return (du if side == "left" else -du), dv

    def inside(self, uv: F64, half_m: float) -> bool:
        return bool(max(abs(uv[0]), abs(uv[1])) <= half_m)


def cursor_on_plane(q: Quat, distance_m: float) -> F64:
    """Where the camera's axis at attitude ``q`` (body x turned) meets the plane ``distance_m`` ahead, in
    the plane's (u, v); NaN when it points away from the plane."""
    axis = quat_to_matrix(q)[:, 0]
    if axis[0] <= 1e-6:
        return np.array([math.nan, math.nan])
    s = distance_m / axis[0]
    return np.array([s * axis[1], s * axis[2]])


def attitude_towards(uv: tuple[float, float], distance_m: float) -> tuple[float, float]:
    """Gimbal yaw and pitch (degrees) pointing the axis at ``uv`` on the plane."""
    u, v = uv
    yaw = math.atan2(u, distance_m)
    pitch = -math.atan2(v, math.hypot(distance_m, u))
    return math.degrees(yaw), math.degrees(pitch)


def _px(uv: F64, size: tuple[int, int], metres_per_px: float) -> np.ndarray:
    return np.round(np.asarray(uv) / metres_per_px + np.array(size) / 2 - 0.5).astype(np.int32)


def tracking_picture(task: TrackingTask, metres_per_px: float) -> np.ndarray:
    """The stepped line as Fig. 11a draws it: the thick blue desired band, red lines at the adequate
    bounds, on white; the plane's centre at the picture's centre."""
    size = (round(2 * (task.half_length_m + 0.2) / metres_per_px), round(1.2 / metres_per_px))
    image = np.full((size[1], size[0], 3), WHITE, np.uint8)
    line = _px(task.corners(), size, metres_per_px).reshape(-1, 1, 2)
    # The adequate bounds as red lines: a red band as wide as them, its inside whitened again.
    for width, colour in (
        (2 * task.adequate_m + 0.008, RED),
        (2 * task.adequate_m - 0.008, WHITE),
        (2 * task.desired_m, BLUE),
    ):
        cv2.polylines(image, [line], False, colour, max(1, round(width / metres_per_px)), cv2.LINE_AA)
    return image


def acquisition_picture(task: AcquisitionTask, metres_per_px: float) -> np.ndarray:
    """The bullseye as Fig. 11b draws it: black and white rings, the blue (desired) and red (adequate)
    squares round its centre, on white."""
    side = round(4 * task.adequate_m / metres_per_px + 4 * task.radius_m / metres_per_px)
    image = np.full((side, side, 3), WHITE, np.uint8)
    centre = (side // 2, side // 2)
    rings = 5
    for i in range(rings, 0, -1):
        radius = round(task.radius_m * i / rings / metres_per_px)
        cv2.circle(image, centre, radius, BLACK if i % 2 else WHITE, -1, cv2.LINE_AA)
    for half, colour in ((task.adequate_m, RED), (task.desired_m, BLUE)):
        h = round(half / metres_per_px)
        cv2.rectangle(
            image,
            (centre[0] - h, centre[1] - h),
            (centre[0] + h, centre[1] + h),
            colour,
            max(2, round(0.006 / metres_per_px)),
            cv2.LINE_AA,
        )
    return image
