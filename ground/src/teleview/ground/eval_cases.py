"""The cases of ``teleview eval prediction``, its scores, and their table.

Today's cases turn the gimbal under a hovering vehicle (a delay x rate grid, zoom changes, yaw offsets
from the omni's axis); the translation cases move the vehicle (lateral drift, an approach to the plane,
a pan with drift) and, with a rangefinder that lies by a fraction, trace PSNR against depth error.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from teleview.ground.compositor import MODES
from teleview.ground.plane_tracker import BASELINES_S

DELAYS_S = (0.1, 0.5, 1.0, 1.5)
RATES_DEG_S = (10.0, 30.0, 60.0)
#: Direction of the turn in the image: mostly yaw, pitching down a little.
TURN_DIRECTION_DEG = -20.0
WARMUP_S = 0.5
ATTITUDE_HZ = 200.0
POSITION_HZ = 50.0
#: How long before the capture the plane sweep's other PTZ pictures were taken (s): as the live ground's.
SWEEP_BASELINES_S = BASELINES_S
#: The autopilot's local position noise (m, 1 sigma: an EKF's output, smooth at the millimetre scale)
#: and its velocity's (m/s).
POSITION_NOISE_M = 0.002
VELOCITY_NOISE_M_S = 0.02
ROTATION_ONLY = "predictive-rotation-only"
#: With a rangefinder: its reading taken as it is, not refined by the PTZ's motion.
RANGE_ONLY = "predictive-rangefinder-only"
TRANSLATION_SPEEDS_M_S = (0.3, 0.5)
TRANSLATION_PLANES_M = (3.0, 6.0)
#: The rangefinder's errors (fractions of the true distance) of the depth-error curve.
#: Runs of each translation case: its scores are their means (one run's IMU and position noise moves
#: a moving case by ±2 dB).
MOVING_TRIALS = 3
#: Runs of each depth-error case (the sweep's precision is the attitudes' noise: its cost is a mean).
DEPTH_TRIALS = 4
DEPTH_ERRORS = (-0.3, -0.2, -0.1, -0.05, 0.05, 0.1, 0.2, 0.3)


@dataclass(frozen=True)
class PredictionCase:
    """One scenario: how long the content is delayed, how fast the gimbal turns, zoom and yaw offset."""

    case: str
    delay_s: float
    rate_deg_s: float
    yaw_offset_deg: float = 0.0
    focal_capture_mm: float = 5.0
    focal_display_mm: float = 5.0
    #: The vehicle's velocity (NED, m/s): +y is lateral to the PTZ's view, +x towards the plane.
    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The inspection plane's distance in this case's world (m; None: the configured world's).
    plane_m: float | None = None
    #: The rangefinder's error as a fraction of the true distance (None: no rangefinder; the compositor
    #: moves through the configured plane).
    depth_error: float | None = None
    #: The modes scored (None: every mode, and rotation-only when the vehicle moves).
    modes: tuple[str, ...] | None = None
    #: Runs of the case, each with its own noise; its scores are their means.
    trials: int = 1
    #: Which run this is (the depth-error cases' run ``i`` all draw the same noise: common random
    #: numbers, so their differences are the depth error's alone).
    trial: int = 0

    @property
    def speed_m_s(self) -> float:
        return float(np.linalg.norm(self.velocity_m_s))


@dataclass(frozen=True)
class Score:
    mode: str
    delay_s: float
    rate_deg_s: float
    case: str
    psnr_db: float
    ssim: float
    valid_fraction: float
    speed_m_s: float = 0.0
    #: The plane's distance in the case's world (m; None: no plane, the world at infinity).
    plane_m: float | None = None
    depth_error: float | None = None
    #: The runs the scores are the means of.
    trials: int = 1


def standard_cases(
    delays: Sequence[float] = DELAYS_S, rates: Sequence[float] = RATES_DEG_S
) -> list[PredictionCase]:
    """The delay x rate grid, zoom changes, and ±40° yaw offsets between the PTZ and the omni's axis."""
    cases = [PredictionCase("rotation", d, r) for d in delays for r in rates]
    d, r = (1.0 if 1.0 in delays else delays[0]), (30.0 if 30.0 in rates else rates[0])
    cases += [
        PredictionCase("zoom-in", d, r, focal_capture_mm=5.0, focal_display_mm=8.0),
        PredictionCase("zoom-out", d, r, focal_capture_mm=8.0, focal_display_mm=5.0),
        PredictionCase("yaw+40", d, r, yaw_offset_deg=40.0),
        PredictionCase("yaw-40", d, r, yaw_offset_deg=-40.0),
    ]
    return cases


def translation_cases(delay_s: float = 1.0) -> list[PredictionCase]:
    """Lateral drift at 0.3 and 0.5 m/s and an approach at 0.5 m/s with the plane at 3 and 6 m, a 30 °/s
    pan with 0.5 m/s drift, and the drift at 6 m with a rangefinder wrong by each of
    :data:`DEPTH_ERRORS`; each the mean of a few runs."""
    cases = [
        PredictionCase("drift", delay_s, 0.0, velocity_m_s=(0.0, v, 0.0), plane_m=d, trials=MOVING_TRIALS)
        for d in TRANSLATION_PLANES_M
        for v in TRANSLATION_SPEEDS_M_S
    ]
    cases += [
        PredictionCase(
            "approach", delay_s, 0.0, velocity_m_s=(0.5, 0.0, 0.0), plane_m=d, trials=MOVING_TRIALS
        )
        for d in TRANSLATION_PLANES_M
    ]
    cases += [
        PredictionCase(
            "pan+drift", delay_s, 30.0, velocity_m_s=(0.0, 0.5, 0.0), plane_m=d, trials=MOVING_TRIALS
        )
        for d in TRANSLATION_PLANES_M
    ]
    cases += [
        PredictionCase(
            f"drift-range{e * 100:+.0f}%",
            delay_s,
            0.0,
            velocity_m_s=(0.0, 0.5, 0.0),
            plane_m=6.0,
            depth_error=e,
            modes=("predictive", RANGE_ONLY),
            trials=DEPTH_TRIALS,
        )
        for e in (0.0, *DEPTH_ERRORS)
    ]
    return cases


def format_table(scores: Sequence[Score], modes: Sequence[str] = (*MODES, ROTATION_ONLY, RANGE_ONLY)) -> str:
    """One row per case: PSNR dB / SSIM / valid % for each mode (a mode not scored in a case is blank;
    ``plane m`` is ``-`` with no plane)."""
    shown = [m for m in modes if any(s.mode == m for s in scores)]
    key_head = f"{'case':<16} {'delay s':>7} {'rate °/s':>8} {'m/s':>4} {'plane m':>7}"
    head = key_head + " | " + " | ".join(f"{m:^22}" for m in shown)
    sub = " " * len(key_head) + " | " + " | ".join(f"{'PSNR':>6} {'SSIM':>6} {'valid':>7}" for _ in shown)
    lines = [head, sub, "-" * len(head)]
    by_case: dict[tuple[str, float, float, float, float | None], dict[str, Score]] = {}
    for s in scores:
        by_case.setdefault((s.case, s.delay_s, s.rate_deg_s, s.speed_m_s, s.plane_m), {})[s.mode] = s
    for (case, delay, rate, speed, plane_m), row in by_case.items():
        cells = []
        for m in shown:
            got = row.get(m)
            cells.append(
                "" if got is None else f"{got.psnr_db:6.2f} {got.ssim:6.3f} {got.valid_fraction * 100:6.1f}%"
            )
        plane = "-" if plane_m is None else f"{plane_m:g}"
        key = f"{case:<16} {delay:>7.1f} {rate:>8.0f} {speed:>4.1f} {plane:>7}"
        lines.append(key + " | " + " | ".join(f"{c:>22}" for c in cells))
    return "\n".join(lines)


def write_json(path: str | Path, scores: Sequence[Score], settings: dict[str, object]) -> None:
    Path(path).write_text(json.dumps({"settings": settings, "cases": [asdict(s) for s in scores]}, indent=2))
