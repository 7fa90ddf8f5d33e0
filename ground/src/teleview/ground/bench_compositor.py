"""``teleview bench compositor``: per-composite time of ``predictive``, of ``predictive`` moved through the
inspection plane (``predictive-translation``: the vehicle drifting 0.1-0.6 m between capture and display
past a plane 6 m ahead), and of ``paper``, beside a plain warp.

All timings are taken in one run, interleaved round-robin, so the ratio to one ``cv2.warpPerspective`` of
the same output size holds on a busy machine even when the absolute figures move.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from teleview.common.geometry import quat_from_euler
from teleview.common.images import Image
from teleview.common.rig import RigConfig
from teleview.ground.compositor import Compositor, Frame, Motion
from teleview.ground.history import NS, AttitudeHistory
from teleview.ground.predict import InspectionPlane
from teleview.sim.render import render_omni, render_ptz
from teleview.sim.world import default_world

SIZES = ((1280, 720), (1920, 1080))
MODES = ("predictive", "predictive-translation", "paper")
TRANSLATION = "predictive-translation"
PLANE_M = 6.0
#: The gimbal turns this far between capture and display, so both PTZ and omni content are used.
TURN_DEG = 20.0
#: The omni camera exposes darker than the PTZ, as real pairs do, so the gain match does real work.
OMNI_EXPOSURE = 0.85


@dataclass(frozen=True)
class BenchResult:
    mode: str
    output: str
    p50_ms: float
    p95_ms: float
    ratio_to_warp: float


def _history() -> AttitudeHistory:
    history = AttitudeHistory(duration_s=10.0)
    for i in range(201):  # 2 s at 100 Hz, turning TURN_DEG per second in yaw
        t = i / 100
        history.add(round(t * NS), quat_from_euler(math.radians(TURN_DEG * t), math.radians(5.0), 0.0))
    return history


def _plain_warp(image: Image, h: np.ndarray, size: tuple[int, int], _i: int) -> object:
    return cv2.warpPerspective(image, h, size)


@dataclass(frozen=True)
class _CompositeJob:
    """One composite per call; the display time walks through a second of motion so no two are alike."""

    compositor: Compositor
    mode: str
    ptz: Frame
    omni: Frame
    history: AttitudeHistory
    size: tuple[int, int]

    def __call__(self, i: int) -> object:
        moving = self.mode == TRANSLATION
        drift = (0.0, -0.1 - 0.5 * (i % 50) / 50, 0.0)  # where the vehicle was, from where it is
        return self.compositor.compose(
            mode="predictive" if moving else self.mode,
            ptz=self.ptz,
            omni=self.omni,
            gimbal=self.history,
            display_ns=NS + (i % 50) * NS // 50,
            size=self.size,
            motion=Motion(drift, drift) if moving else None,
        )


def run_bench(
    *, iterations: int = 200, sizes: Sequence[tuple[int, int]] = SIZES, progress: bool = True
) -> list[BenchResult]:
    rig = RigConfig()
    world = default_world()
    ptz_model = rig.ptz.model()
    q0 = quat_from_euler(0.0, math.radians(5.0), 0.0)
    ptz = Frame(render_ptz(world, ptz_model, q0, 5.0), 0, 5.0)
    omni_image = render_omni(world, rig.omni.camera(), rig.omni.r_bo(), rig.omni.t_bo())
    omni = Frame(np.asarray(cv2.convertScaleAbs(omni_image, alpha=OMNI_EXPOSURE)), 0)
    history = _history()
    compositor = Compositor(rig)
    moving = Compositor(rig, plane=InspectionPlane(distance_m=PLANE_M))
    warp_h = ptz_model.intrinsics(5.0, (1280, 720)) @ np.linalg.inv(ptz_model.intrinsics(5.0))
    results: list[BenchResult] = []
    for size in sizes:
        h = np.diag([size[0] / 1280, size[1] / 720, 1.0]) @ warp_h
        jobs: dict[str, Callable[[int], object]] = {
            "warp": functools.partial(_plain_warp, ptz.image, h, size)
        }
        for mode in MODES:
            jobs[mode] = _CompositeJob(
                moving if mode == TRANSLATION else compositor, mode, ptz, omni, history, size
            )
        times: dict[str, list[float]] = {name: [] for name in jobs}
        for job in jobs.values():  # warm up caches and OpenCV's thread pool
            job(0)
        label = f"{size[0]}x{size[1]}"
        for i in tqdm(range(iterations), desc=f"bench {label}", disable=not progress, file=sys.stderr):
            for name, job in jobs.items():
                t0 = time.perf_counter()
                job(i)
                times[name].append((time.perf_counter() - t0) * 1e3)
        warp_p50 = float(np.percentile(times["warp"], 50))
        for mode in MODES:
            p50 = float(np.percentile(times[mode], 50))
            p95 = float(np.percentile(times[mode], 95))
            results.append(BenchResult(mode, label, p50, p95, p50 / warp_p50))
        results.append(BenchResult("warp", label, warp_p50, float(np.percentile(times["warp"], 95)), 1.0))
    return results


def format_results(results: Sequence[BenchResult]) -> str:
    lines = [f"{'mode':<22} {'output':>10} {'p50 ms':>8} {'p95 ms':>8} {'x warp':>7}"]
    lines += [
        f"{r.mode:<22} {r.output:>10} {r.p50_ms:8.2f} {r.p95_ms:8.2f} {r.ratio_to_warp:7.2f}" for r in results
    ]
    return "\n".join(lines)


def write_json(path: str | Path, results: Sequence[BenchResult], settings: dict[str, object]) -> None:
    Path(path).write_text(
        json.dumps({"settings": settings, "results": [asdict(r) for r in results]}, indent=2)
    )
