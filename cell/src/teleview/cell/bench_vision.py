"""``teleview bench servo-vision``: the image front end's cost and accuracy per pair, on the simulated cell.

Pairs at random TCP poses around the goal (±50 mm, ±5° about each axis), each JPEG-coded as the stereo
source sends it; per pair the decode time, the measurement time (segmentation, disparity, refinement,
three points, Kabsch) and the measured TCP pose against the pose the arm had.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from teleview.cell.camera.base import side_by_side, split
from teleview.cell.pose import pose_distance
from teleview.cell.sim_cell import SimCell
from teleview.cell.stereo import Intrinsics
from teleview.cell.vision import StereoVision, Taught, teach

GOAL = np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class VisionFigures:
    pairs: int
    found: int
    decode_ms: tuple[float, float]  # mean, p95
    measure_ms: tuple[float, float]
    error_mm: tuple[float, float]
    error_deg: tuple[float, float]

    def table(self) -> str:
        rows = [
            ("JPEG decode, ms", self.decode_ms),
            ("measure, ms", self.measure_ms),
            ("position error, mm", self.error_mm),
            ("rotation error, deg", self.error_deg),
        ]
        lines = [f"{self.found} of {self.pairs} pairs gave a pose", f"{'':22}{'mean':>8}{'p95':>8}"]
        lines += [f"{name:22}{mean:8.2f}{p95:8.2f}" for name, (mean, p95) in rows]
        return "\n".join(lines)


def _stats(values: list[float]) -> tuple[float, float]:
    return (float(np.mean(values)), float(np.percentile(values, 95))) if values else (float("nan"),) * 2


def bench(pairs: int, *, seed: int = 1, progress: Callable[[int], None] | None = None) -> VisionFigures:
    if pairs < 1:
        raise ValueError(f"--pairs must be at least 1, got {pairs}")
    cell = SimCell()
    cam = Intrinsics.ideal(cell.size, focal_px=cell.focal_px, baseline_m=cell.baseline_m)
    rec, _, points = teach(*cell.render(GOAL), (640, 480), cam)
    vision = StereoVision(Taught(rec, points, GOAL), cam, mount=cell.mount, desired_tcp=GOAL)
    rng = np.random.default_rng(seed)
    decode, measure, err_mm, err_deg = [], [], [], []
    for i in range(pairs):
        truth = GOAL + np.concatenate([rng.uniform(-0.05, 0.05, 3), np.radians(rng.uniform(-5, 5, 3))])
        ok, jpeg = cv2.imencode(".jpg", side_by_side(*cell.render(truth)), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        t0 = time.perf_counter()
        image = np.asarray(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), np.uint8)
        t1 = time.perf_counter()
        found = vision.measure(*split(image))
        t2 = time.perf_counter()
        decode.append((t1 - t0) * 1000)
        measure.append((t2 - t1) * 1000)
        if found.pose is not None:
            mm, deg = pose_distance(found.pose, truth)
            err_mm.append(mm)
            err_deg.append(deg)
        if progress is not None:
            progress(i + 1)
    return VisionFigures(pairs, len(err_mm), _stats(decode), _stats(measure), _stats(err_mm), _stats(err_deg))
