"""What a simulated camera costs per frame: its render beside one ``warpPerspective`` of the same size.

Measured interleaved in one run, as CPU time of one thread with OpenCV's threads off: what each costs the
machine, unaffected by other processes taking the cores meanwhile (wall times on a busy 2-core machine
scatter by 2x). The attitude changes at every frame as the IMU noise makes it, so no render is answered
from the driver's cache.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from teleview.common.geometry import Quat, quat_from_euler, quat_to_matrix
from teleview.common.rig import RigConfig
from teleview.sim.render import render_omni_fast, render_ptz_fast
from teleview.sim.world import World

#: A homography like a small turn of the view: a warp of a picture onto itself.
_TURN = np.array([[1.01, 0.02, 3.0], [-0.01, 0.99, 2.0], [1e-6, 2e-6, 1.0]])


@dataclass(frozen=True)
class RenderCost:
    """p50 CPU milliseconds per frame of a camera's render and of one warp of its size, and their ratio."""

    render_ms_p50: float
    warp_ms_p50: float

    @property
    def ratio(self) -> float:
        return self.render_ms_p50 / self.warp_ms_p50

    def as_dict(self) -> dict[str, float]:
        return {
            "render_ms_p50": round(self.render_ms_p50, 2),
            "warp_ms_p50": round(self.warp_ms_p50, 2),
            "render_per_warp": round(self.ratio, 2),
        }


def _p50_ms(samples: list[float]) -> float:
    return sorted(samples)[len(samples) // 2] * 1e3


def _interleaved(render: Callable[[], object], warp: Callable[[], object], frames: int) -> RenderCost:
    render()
    warp()  # first calls: caches and buffers
    render_s, warp_s = [], []
    for _ in range(frames):
        started = time.thread_time()
        render()
        render_s.append(time.thread_time() - started)
        started = time.thread_time()
        warp()
        warp_s.append(time.thread_time() - started)
    return RenderCost(_p50_ms(render_s), _p50_ms(warp_s))


def render_costs(world: World, rig: RigConfig, *, zoom_mm: float, frames: int = 40) -> dict[str, RenderCost]:
    """The PTZ's and the omni camera's render cost at the rig's sizes, each beside its warp."""
    rng = np.random.default_rng(0)
    ptz = rig.ptz.model()
    omni = rig.omni.camera()

    def attitude() -> Quat:
        yaw, pitch, roll = rng.normal(0.0, math.radians(0.02), 3)  # as IMU noise moves a still gimbal
        return quat_from_euler(0.6 + yaw, -0.3 + pitch, roll)

    def render_ptz() -> object:
        return render_ptz_fast(world, ptz, attitude(), zoom_mm)

    def render_omni() -> object:
        r_wb = quat_to_matrix(attitude())
        return render_omni_fast(world, omni, r_wb @ rig.omni.r_bo(), r_wb @ rig.omni.t_bo())

    costs: dict[str, RenderCost] = {}
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # all the work on the thread whose CPU time is taken
    try:
        for name, render, (width, height), n in (
            ("ptz", render_ptz, (ptz.width, ptz.height), frames),
            ("omni", render_omni, (omni.width, omni.height), max(5, frames // 4)),  # 10x the PTZ's time
        ):
            picture = rng.integers(0, 256, (height, width, 3), np.uint8)
            warp = functools.partial(cv2.warpPerspective, picture, _TURN, (width, height))
            costs[name] = _interleaved(render, warp, n)
    finally:
        cv2.setNumThreads(threads)
    return costs
