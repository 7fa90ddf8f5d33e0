"""``teleview eval prediction``: every compositor mode scored against the true PTZ view at display time.

Each case simulates the gimbal turning (yaw with some pitch) under the configured dynamics; the PTZ and
omni frames are rendered at capture time, the gimbal's IMU (with noise) fills the attitude history up to
display time T = capture + delay, and each mode's composite is compared with the exact render at T.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from skimage.metrics import structural_similarity
from tqdm import tqdm

from teleview.common.images import Image
from teleview.common.rig import RigConfig
from teleview.ground.compositor import MODES, Compositor, Frame
from teleview.ground.history import NS, AttitudeHistory
from teleview.ground.predict import InspectionPlane
from teleview.sim.gimbal_dynamics import GimbalDynamics, GimbalDynamicsConfig, measure
from teleview.sim.render import render_omni, render_ptz
from teleview.sim.world import World

DELAYS_S = (0.1, 0.5, 1.0, 1.5)
RATES_DEG_S = (10.0, 30.0, 60.0)
#: Direction of the turn in the image: mostly yaw, pitching down a little.
TURN_DIRECTION_DEG = -20.0
WARMUP_S = 0.5
ATTITUDE_HZ = 200.0


@dataclass(frozen=True)
class PredictionCase:
    """One scenario: how long the content is delayed, how fast the gimbal turns, zoom and yaw offset."""

    case: str
    delay_s: float
    rate_deg_s: float
    yaw_offset_deg: float = 0.0
    focal_capture_mm: float = 5.0
    focal_display_mm: float = 5.0


@dataclass(frozen=True)
class Score:
    mode: str
    delay_s: float
    rate_deg_s: float
    case: str
    psnr_db: float
    ssim: float
    valid_fraction: float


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


@dataclass(frozen=True)
class PredictionRun:
    """Simulated gimbal over one case: the history the ground would hold, and the true attitudes."""

    history: AttitudeHistory
    q_capture: np.ndarray
    q_display: np.ndarray
    capture_ns: int
    display_ns: int


def _simulate(
    case: PredictionCase, dynamics: GimbalDynamicsConfig, rng: np.random.Generator
) -> PredictionRun:
    direction = math.radians(TURN_DIRECTION_DEG)
    sign = -1.0 if case.yaw_offset_deg < 0 else 1.0
    yaw_rate = sign * case.rate_deg_s * math.cos(direction)
    pitch_rate = case.rate_deg_s * math.sin(direction)
    gimbal = GimbalDynamics(dynamics, yaw_deg=case.yaw_offset_deg - yaw_rate * WARMUP_S, pitch_deg=10.0)
    gimbal.command_rate(yaw_rate, pitch_rate)
    history = AttitudeHistory(duration_s=WARMUP_S + case.delay_s + 1.0)
    dt = 1.0 / ATTITUDE_HZ
    steps = round((WARMUP_S + case.delay_s) * ATTITUDE_HZ)
    capture_step = round(WARMUP_S * ATTITUDE_HZ)
    q_capture = q_display = gimbal.state().q
    for i in range(steps + 1):
        if i:
            gimbal.step(dt)
        state = gimbal.state()
        if i == capture_step:
            q_capture = state.q
        q_display = state.q
        q_meas, rate_meas = measure(state, rng, dynamics.imu_noise_deg)
        history.add(round(i * dt * NS), q_meas, rate_meas)
    return PredictionRun(
        history=history,
        q_capture=q_capture,
        q_display=q_display,
        capture_ns=round(capture_step * dt * NS),
        display_ns=round(steps * dt * NS),
    )


def score(image: Image, truth: Image) -> tuple[float, float]:
    """PSNR (dB) and SSIM (grey levels) of ``image`` against ``truth``."""
    psnr = float(cv2.PSNR(image, truth))
    grey_a = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    grey_b = cv2.cvtColor(truth, cv2.COLOR_BGR2GRAY)
    return psnr, float(structural_similarity(grey_a, grey_b, data_range=255))


def evaluate(
    *,
    rig: RigConfig,
    world: World,
    cases: Iterable[PredictionCase],
    truth: RigConfig | None = None,
    size: tuple[int, int] = (960, 540),
    plane: InspectionPlane | None = None,
    dynamics: GimbalDynamicsConfig | None = None,
    modes: Sequence[str] = MODES,
    seed: int = 1,
    progress: bool = True,
) -> list[Score]:
    """Score ``modes`` over ``cases``; the body hovers level, so the omni image is rendered once. The
    cameras are ``truth`` (default: ``rig``); the compositor knows them as ``rig`` (a calibration of them)."""
    compositor = Compositor(rig, plane=plane)
    results: list[Score] = []
    for case, run, true_view, ptz, omni in case_frames(
        rig=rig,
        world=world,
        cases=cases,
        truth=truth,
        size=size,
        dynamics=dynamics,
        seed=seed,
        progress=progress,
    ):
        for mode in modes:
            compositor.reset()
            out = compositor.compose(
                mode=mode,
                ptz=ptz,
                omni=omni,
                gimbal=run.history,
                display_ns=run.display_ns,
                size=size,
                zoom_mm=case.focal_display_mm,
            )
            psnr, ssim = score(out.image, true_view)
            valid = 1.0 if mode == "delayed" else 1.0 - out.meta.empty_fraction
            results.append(Score(mode, case.delay_s, case.rate_deg_s, case.case, psnr, ssim, valid))
    return results


def case_frames(
    *,
    rig: RigConfig,
    world: World,
    cases: Iterable[PredictionCase],
    truth: RigConfig | None = None,
    size: tuple[int, int] = (960, 540),
    dynamics: GimbalDynamicsConfig | None = None,
    seed: int = 1,
    progress: bool = True,
) -> Iterator[tuple[PredictionCase, PredictionRun, Image, Frame, Frame]]:
    """Each case's simulated run, the true view at display time, and the PTZ and omni frames captured;
    the body hovers level, so the omni image is rendered once."""
    dyn = dynamics or GimbalDynamicsConfig()
    real = truth or rig
    ptz_model = real.ptz.model()
    omni_image = render_omni(world, real.omni.camera(), real.omni.r_bo(), real.omni.t_bo())
    rng = np.random.default_rng(seed)
    case_list = list(cases)
    for case in tqdm(case_list, desc="eval prediction", unit="case", disable=not progress, file=sys.stderr):
        run = _simulate(case, dyn, rng)
        # The true view at T uses the true attitude; the history holds the noisy IMU samples.
        true_view = render_ptz(world, ptz_model, run.q_display, case.focal_display_mm, size=size)
        ptz = Frame(
            render_ptz(world, ptz_model, run.q_capture, case.focal_capture_mm),
            run.capture_ns,
            case.focal_capture_mm,
        )
        yield case, run, true_view, ptz, Frame(omni_image, run.capture_ns)


def format_table(scores: Sequence[Score], modes: Sequence[str] = MODES) -> str:
    """One row per case: PSNR dB / SSIM / valid % for each mode."""
    head = f"{'case':<9} {'delay s':>7} {'rate °/s':>8} | " + " | ".join(f"{m:^22}" for m in modes)
    sub = f"{'':<9} {'':>7} {'':>8} | " + " | ".join(f"{'PSNR':>6} {'SSIM':>6} {'valid':>7}" for _ in modes)
    lines = [head, sub, "-" * len(head)]
    by_case: dict[tuple[str, float, float], dict[str, Score]] = {}
    for s in scores:
        by_case.setdefault((s.case, s.delay_s, s.rate_deg_s), {})[s.mode] = s
    for (case, delay, rate), row in by_case.items():
        cells = []
        for m in modes:
            got = row.get(m)
            cells.append(
                "" if got is None else f"{got.psnr_db:6.2f} {got.ssim:6.3f} {got.valid_fraction * 100:6.1f}%"
            )
        lines.append(f"{case:<9} {delay:>7.1f} {rate:>8.0f} | " + " | ".join(f"{c:>22}" for c in cells))
    return "\n".join(lines)


def write_json(path: str | Path, scores: Sequence[Score], settings: dict[str, object]) -> None:
    Path(path).write_text(json.dumps({"settings": settings, "cases": [asdict(s) for s in scores]}, indent=2))
