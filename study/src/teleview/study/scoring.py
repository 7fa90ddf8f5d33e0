"""A run's score (seed 000 §IV, §VII.A): the tracking error as the unsigned area of the red dot's path
outside the desired band, in the task plane's m² and in the PTZ's px²; the time; whether the desired and
the adequate bounds were met; and a simulated operator's Cooper-Harper rating from those (the decision
tree of Fig. 5: controllable? adequate attainable with tolerable workload? satisfactory?)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from teleview.common.study_tasks import AcquisitionTask, TrackingTask

#: The share of the path (along the line) that must lie within a band for its bound to count as met.
WITHIN = 0.9
#: Stick reversals per second above which the workload counts as high (more compensation).
BUSY_REVERSALS_S = 1.0
#: The operator's own compensation (its gain lowered, or its time spent waiting: 0-1) above which too.
BUSY_COMPENSATION = 0.5


@dataclass
class RunResult:
    task: str
    completed: bool
    time_s: float
    error_area_m2: float | None
    error_area_px2: float | None
    desired_met: bool
    adequate_met: bool
    rating: int
    reversals: int
    compensation: float = 0.0
    path: list[tuple[float, float, float]] = field(default_factory=list)  # (t s, u m, v m)
    operator: str = ""
    delay_s: float = 0.0
    prediction: bool = True
    start: str = ""

    def record(self, *, with_path: bool = False) -> dict[str, Any]:
        out = asdict(self)
        if not with_path:
            del out["path"]
        return out


def cooper_harper(*, controllable: bool, adequate: bool, desired: bool, busy: bool) -> int:
    """The rating the decision tree gives: 10 when control was lost; 7-9 when adequate performance was
    not attained; 4-6 when desired was not; 1-3 when it was (the higher of each pair with a high
    workload, as a person rates the compensation it took)."""
    if not controllable:
        return 10
    if not adequate:
        return 8 if busy else 7
    if not desired:
        return 5 if busy else 4
    return 3 if busy else 2


def _within(deviation: np.ndarray, weights: np.ndarray, bound: float) -> float:
    total = float(weights.sum())
    return float(weights[deviation <= bound].sum()) / total if total > 0 else 0.0


def score_tracking(
    task: TrackingTask,
    path: Sequence[tuple[float, float, float]],
    reversals: int,
    distance_m: float,
    focal_px: float,
    *,
    compensation: float = 0.0,
) -> RunResult:
    """The path against the line: the area outside the desired band (∑ excess · |Δu|, trapezoids), time to
    the line's end, the bounds met; ``focal_px`` over ``distance_m`` turns m² into the PTZ's px²."""
    p = np.asarray(path, np.float64).reshape(-1, 3)
    lost = bool(np.isnan(p[:, 1:]).any())
    p = p[~np.isnan(p[:, 1:]).any(axis=1)]
    completed = not lost and len(p) > 0 and task.done(p[-1, 1:])
    time_s = float(p[-1, 0]) if len(p) else 0.0
    deviation = task.deviation(p[:, 1:]) if len(p) else np.zeros(0)
    excess = np.maximum(0.0, deviation - task.desired_m)
    du = np.abs(np.diff(p[:, 1])) if len(p) > 1 else np.zeros(0)
    area = float(np.sum(du * (excess[1:] + excess[:-1]) / 2)) if len(du) else 0.0
    weights = np.concatenate([du, [0.0]]) if len(du) else np.zeros(len(p))
    desired = completed and time_s <= task.desired_s and _within(deviation, weights, task.desired_m) >= WITHIN
    adequate = (
        completed and time_s <= task.adequate_s and _within(deviation, weights, task.adequate_m) >= WITHIN
    )
    busy = reversals / max(time_s, 1e-9) > BUSY_REVERSALS_S or compensation > BUSY_COMPENSATION
    rating = cooper_harper(controllable=not lost, adequate=adequate, desired=desired, busy=busy)
    return RunResult(
        "tracking",
        completed,
        time_s,
        area,
        area * (focal_px / distance_m) ** 2,
        desired,
        adequate,
        rating,
        reversals,
        compensation,
        [(t, u, v) for t, u, v in p.tolist()],
    )


def _dwell_end(p: np.ndarray, task: AcquisitionTask, half_m: float) -> float | None:
    """When the dot had first stayed ``dwell_s`` inside the square of half side ``half_m``, or None."""
    inside = np.maximum(np.abs(p[:, 1]), np.abs(p[:, 2])) <= half_m
    entered = None
    for t, ok in zip(p[:, 0], inside, strict=True):
        if not ok:
            entered = None
        elif entered is None:
            entered = t
        elif t - entered >= task.dwell_s - 1e-9:
            return float(t)
    return None


def score_acquisition(
    task: AcquisitionTask,
    path: Sequence[tuple[float, float, float]],
    reversals: int,
    *,
    compensation: float = 0.0,
) -> RunResult:
    """The time to acquire (the dot held ``dwell_s`` in the desired square; the time is when that began)
    and the bounds met: desired within ``desired_s``, adequate (its square) within ``adequate_s``."""
    p = np.asarray(path, np.float64).reshape(-1, 3)
    lost = bool(np.isnan(p[:, 1:]).any())
    p = p[~np.isnan(p[:, 1:]).any(axis=1)]
    desired_end = _dwell_end(p, task, task.desired_m) if len(p) else None
    adequate_end = _dwell_end(p, task, task.adequate_m) if len(p) else None
    completed = desired_end is not None
    time_s = (desired_end - task.dwell_s) if desired_end is not None else (float(p[-1, 0]) if len(p) else 0.0)
    desired = completed and time_s <= task.desired_s
    adequate = adequate_end is not None and adequate_end - task.dwell_s <= task.adequate_s
    busy = reversals / max(time_s, 1e-9) > BUSY_REVERSALS_S or compensation > BUSY_COMPENSATION
    rating = cooper_harper(controllable=not lost, adequate=adequate, desired=desired, busy=busy)
    return RunResult(
        "acquisition",
        completed,
        time_s,
        None,
        None,
        desired,
        adequate,
        rating,
        reversals,
        compensation,
        [(t, u, v) for t, u, v in p.tolist()],
    )
