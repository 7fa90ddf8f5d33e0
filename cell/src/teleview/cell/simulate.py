"""Seed 001's §6.3 simulations of one axis: an integrating plant seen through the vision dead time,
under the cascaded Smith predictor or the P controller, with a step set-point and a load disturbance."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from teleview.cell.control import CascadeSmith, PController

F64 = NDArray[np.float64]
SETTLING_BAND = 0.02


@dataclass(frozen=True)
class Response:
    t: F64
    r: F64
    y: F64  # the output as measured, t_d late (seed 001's y)


def simulate(
    controller: CascadeSmith | PController,
    *,
    t_d: float,
    dt: float = 0.01,
    duration: float = 30.0,
    step_at: float = 1.0,
    step: float = 1.0,
    disturbance_at: float | None = None,
    disturbance: float = 0.1,
) -> Response:
    """Plant x' = v + d, measured y(t) = x(t - t_d); set-point ``step`` from ``step_at``, a load disturbance
    ``disturbance`` at the plant input from ``disturbance_at``. A Smith predictor with the measured dead
    time is told each measurement's capture time, t - t_d."""
    n, nd = round(duration / dt), round(t_d / dt)
    controller.reset(0.0)
    x = 0.0
    line: deque[float] = deque([0.0] * nd, maxlen=max(1, nd))
    t = np.arange(n, dtype=np.float64) * dt
    r = np.where(t >= step_at, step, 0.0)
    y = np.zeros(n)
    for k in range(n):
        y[k] = line[0] if nd else x
        v = controller.step(float(r[k]), float(y[k]), now=float(t[k]), measured_at=(k - nd) * dt)
        d = disturbance if disturbance_at is not None and t[k] >= disturbance_at else 0.0
        if nd:
            line.append(x)
        x += (v + d) * dt
    return Response(t, r, y)


def fopdt(t: F64, *, lam: float, t_d: float, step_at: float, step: float = 1.0) -> F64:
    """The target set-point response 1/(λs + 1)·e^(-t_d s) to a step at ``step_at``."""
    s = np.clip(t - step_at - t_d, 0.0, None)
    return np.where(t >= step_at + t_d, step * (1.0 - np.exp(-s / lam)), 0.0)


@dataclass(frozen=True)
class ServoFigures:
    settling_s: float
    overshoot_pct: float
    iae: float
    disturbance_peak: float | None
    steady_state_error: float


def figures(
    resp: Response, *, step_at: float, step: float = 1.0, disturbance_at: float | None = None
) -> ServoFigures:
    """Settling time (2 % band, from the step; before any disturbance), overshoot, IAE over the run, the
    largest deviation after the disturbance, and the error at the end."""
    t, r, y = resp.t, resp.r, resp.y
    end = t < disturbance_at if disturbance_at is not None else np.ones_like(t, dtype=bool)
    after = (t >= step_at) & end
    outside = np.abs(y - step) > SETTLING_BAND * abs(step)
    idx = np.flatnonzero(after & outside)
    settled_at = t[idx[-1] + 1] if idx.size and idx[-1] + 1 < t.size and end[idx[-1] + 1] else float("nan")
    if not idx.size:
        settled_at = step_at
    dt = float(t[1] - t[0])
    peak = None
    if disturbance_at is not None:
        peak = float(np.max(np.abs(y[t >= disturbance_at] - r[t >= disturbance_at])))
    return ServoFigures(
        settling_s=float(settled_at - step_at),
        overshoot_pct=float(max(0.0, (np.max(y[after]) - step) / step * 100)) if after.any() else 0.0,
        iae=float(np.sum(np.abs(r - y)) * dt),
        disturbance_peak=peak,
        steady_state_error=float(abs(r[-1] - y[-1])),
    )
