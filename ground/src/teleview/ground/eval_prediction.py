"""``teleview eval prediction``: every compositor mode scored against the true PTZ view at display time.

Each case simulates the gimbal turning (yaw with some pitch) under the configured dynamics, and the
vehicle moving at a constant velocity (translation cases: lateral drift, an approach to the plane, a pan
with drift); the PTZ and omni frames are rendered at capture time from where the vehicle was, the
gimbal's IMU (with noise) fills the attitude history and the autopilot's local position (with noise) the
position history up to display time T = capture + delay, and each mode's composite is compared with the
exact render at T from where the vehicle is then. Translation cases are also scored rotation-only
(``predictive-rotation-only``: today's prediction, which assumes a hovering vehicle), and with a
rangefinder that lies by a fraction (the PSNR against depth error curve).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from skimage.metrics import structural_similarity
from tqdm import tqdm

from teleview.common.cameras import ZoomPinhole
from teleview.common.geometry import optical_rotation
from teleview.common.images import Image
from teleview.common.rig import RigConfig
from teleview.ground.compositor import MODES, Composite, Compositor, Frame, Motion
from teleview.ground.eval_cases import (
    ATTITUDE_HZ,
    DELAYS_S,
    POSITION_HZ,
    POSITION_NOISE_M,
    RANGE_ONLY,
    RATES_DEG_S,
    ROTATION_ONLY,
    SWEEP_BASELINES_S,
    TURN_DIRECTION_DEG,
    VELOCITY_NOISE_M_S,
    WARMUP_S,
    PredictionCase,
    Score,
    format_table,
    standard_cases,
    translation_cases,
    write_json,
)
from teleview.ground.history import NS, AttitudeHistory
from teleview.ground.plane_depth import ATTITUDE_SMOOTH_NS, SweepPicture, refine_motion
from teleview.ground.positions import PositionHistory
from teleview.ground.predict import InspectionPlane
from teleview.sim.gimbal_dynamics import GimbalDynamics, GimbalDynamicsConfig, measure
from teleview.sim.render import render_omni, render_omni_fast, render_ptz, render_ptz_fast
from teleview.sim.world import Plane, World

__all__ = [
    "DELAYS_S",
    "RATES_DEG_S",
    "PredictionCase",
    "Score",
    "case_frames",
    "evaluate",
    "format_table",
    "score",
    "standard_cases",
    "translation_cases",
    "write_json",
]


@dataclass(frozen=True)
class PredictionRun:
    """Simulated gimbal and vehicle over one case: the histories the ground would hold, the true
    attitudes, and where the vehicle was at capture (from where it is at display, m)."""

    history: AttitudeHistory
    positions: PositionHistory
    q_capture: np.ndarray
    q_display: np.ndarray
    capture_ns: int
    display_ns: int
    centre_capture: np.ndarray
    #: Earlier PTZ pictures' times and true attitudes (the plane sweep's other pictures), and the
    #: pictures themselves once rendered.
    earlier: tuple[tuple[int, np.ndarray], ...] = ()
    earlier_frames: tuple[Frame, ...] = ()

    def centre_at(self, t_ns: int) -> np.ndarray:
        """The PTZ's true centre at ``t_ns`` from its centre at display (the vehicle's velocity is even)."""
        return self.centre_capture * (self.display_ns - t_ns) / (self.display_ns - self.capture_ns)


def _simulate(
    case: PredictionCase,
    dynamics: GimbalDynamicsConfig,
    rng: np.random.Generator,
    position_rng: np.random.Generator,
    position_noise_m: float,
) -> PredictionRun:
    direction = math.radians(TURN_DIRECTION_DEG)
    sign = -1.0 if case.yaw_offset_deg < 0 else 1.0
    yaw_rate = sign * case.rate_deg_s * math.cos(direction)
    pitch_rate = case.rate_deg_s * math.sin(direction)
    # The plane sweep's other picture is taken before the capture: a longer run-up for it.
    warmup = WARMUP_S if case.depth_error is None else max(SWEEP_BASELINES_S) + 0.1
    gimbal = GimbalDynamics(dynamics, yaw_deg=case.yaw_offset_deg - yaw_rate * warmup, pitch_deg=10.0)
    gimbal.command_rate(yaw_rate, pitch_rate)
    history = AttitudeHistory(duration_s=warmup + case.delay_s + 1.0)
    dt = 1.0 / ATTITUDE_HZ
    steps = round((warmup + case.delay_s) * ATTITUDE_HZ)
    capture_step = round(warmup * ATTITUDE_HZ)
    earlier_steps = {
        capture_step - round(b * ATTITUDE_HZ) for b in SWEEP_BASELINES_S if case.depth_error is not None
    }
    earlier: list[tuple[int, np.ndarray]] = []
    q_capture = q_display = gimbal.state().q
    for i in range(steps + 1):
        if i:
            gimbal.step(dt)
        state = gimbal.state()
        if i in earlier_steps:
            earlier.append((round(i * dt * NS), state.q))
        if i == capture_step:
            q_capture = state.q
        q_display = state.q
        q_meas, rate_meas = measure(state, rng, dynamics.imu_noise_deg)
        history.add(round(i * dt * NS), q_meas, rate_meas)
    capture_ns, display_ns = round(capture_step * dt * NS), round(steps * dt * NS)
    # The positions' noise has a stream of its own: the attitudes' is as it was before positions were.
    positions = _positions(case, display_ns, position_rng, position_noise_m)
    velocity = np.asarray(case.velocity_m_s, np.float64)
    return PredictionRun(
        history=history,
        positions=positions,
        q_capture=q_capture,
        q_display=q_display,
        capture_ns=capture_ns,
        display_ns=display_ns,
        centre_capture=velocity * (capture_ns - display_ns) / NS,
        earlier=tuple(earlier),
    )


def _positions(
    case: PredictionCase, display_ns: int, rng: np.random.Generator, noise_m: float
) -> PositionHistory:
    """The autopilot's noisy local positions at :data:`POSITION_HZ` up to ``display_ns`` (the origin is
    where the vehicle is then), and the rangefinder's reading when the case has one."""
    positions = PositionHistory(duration_s=display_ns / NS + 1.0)
    velocity = np.asarray(case.velocity_m_s, np.float64)
    for i in range(round(display_ns / NS * POSITION_HZ) + 1):
        t_ns = round(i * NS / POSITION_HZ)
        true = velocity * (t_ns - display_ns) / NS
        positions.add(
            t_ns,
            true + rng.normal(0.0, noise_m, 3),
            velocity + rng.normal(0.0, VELOCITY_NOISE_M_S, 3),
            now_ns=display_ns,
        )
    if case.depth_error is not None and case.plane_m is not None:
        positions.add_range(display_ns, case.plane_m * (1.0 + case.depth_error), now_ns=display_ns)
    return positions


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
    position_noise_m: float = POSITION_NOISE_M,
    progress: bool = True,
) -> list[Score]:
    """Score ``modes`` over ``cases``. The cameras are ``truth`` (default: ``rig``); the compositor knows
    them as ``rig`` (a calibration of them). A case with its own plane is rendered in ``world``'s scene
    with that plane, and composed knowing it (or the rangefinder's reading of it)."""
    compositors: dict[float | None, Compositor] = {}
    results: list[Score] = []
    runs = [dataclasses.replace(case, trial=i) for case in cases for i in range(case.trials)]
    for case, run, true_view, ptz, omni in case_frames(
        rig=rig,
        world=world,
        cases=runs,
        truth=truth,
        size=size,
        dynamics=dynamics,
        seed=seed,
        position_noise_m=position_noise_m,
        progress=progress,
    ):
        known = InspectionPlane(distance_m=case.plane_m) if case.plane_m is not None else plane
        key = None if known is None else known.distance_m
        compositor = compositors.get(key) or compositors.setdefault(key, Compositor(rig, plane=known))
        motion = _motion(case, run, compositor.plane)
        refined = _refined(motion, case, run, ptz, compositor)
        plane_m = case.plane_m if case.plane_m is not None else (None if plane is None else plane.distance_m)
        for mode in _case_modes(case, modes):
            compositor.reset()
            out = compositor.compose(
                mode="predictive" if mode in (ROTATION_ONLY, RANGE_ONLY) else mode,
                ptz=ptz,
                omni=omni,
                gimbal=run.history,
                display_ns=run.display_ns,
                size=size,
                zoom_mm=case.focal_display_mm,
                motion={ROTATION_ONLY: None, "predictive": refined}.get(mode, motion),
            )
            results.append(_scored(mode, case, out, true_view, plane_m))
    return _means(results)


def _scored(mode: str, case: PredictionCase, out: Composite, truth: Image, plane_m: float | None) -> Score:
    psnr, ssim = score(out.image, truth)
    valid = 1.0 if mode == "delayed" else 1.0 - out.meta.empty_fraction
    return Score(
        mode,
        case.delay_s,
        case.rate_deg_s,
        case.case,
        psnr,
        ssim,
        valid,
        speed_m_s=round(case.speed_m_s, 6),
        plane_m=plane_m,
        depth_error=case.depth_error,
    )


def _means(scores: Sequence[Score]) -> list[Score]:
    """One score per case and mode: the mean of a case's trials."""
    groups: dict[tuple[object, ...], list[Score]] = {}
    for s in scores:
        key = (s.mode, s.case, s.delay_s, s.rate_deg_s, s.speed_m_s, s.plane_m, s.depth_error)
        groups.setdefault(key, []).append(s)
    return [
        dataclasses.replace(
            g[0],
            psnr_db=float(np.mean([s.psnr_db for s in g])),
            ssim=float(np.mean([s.ssim for s in g])),
            valid_fraction=float(np.mean([s.valid_fraction for s in g])),
            trials=len(g),
        )
        for g in groups.values()
    ]


def _refined(
    motion: Motion | None, case: PredictionCase, run: PredictionRun, ptz: Frame, compositor: Compositor
) -> Motion | None:
    """With a rangefinder, the plane's distance measured by the PTZ's own motion around its reading
    (:mod:`teleview.ground.plane_depth`), as the ground does; otherwise ``motion`` itself."""
    if motion is None or not run.earlier_frames or case.depth_error is None:
        return motion
    model = compositor.ptz_model

    def picture(frame: Frame, t_ns: int) -> SweepPicture:
        assert frame.focal_mm is not None
        size = (frame.image.shape[1], frame.image.shape[0])
        centre = run.positions.at(t_ns) - run.positions.at(run.display_ns)
        return SweepPicture(
            frame.image,
            model.intrinsics(frame.focal_mm, size),
            optical_rotation(run.history.smoothed(t_ns, ATTITUDE_SMOOTH_NS)),
            centre,
        )

    olders = [picture(f, f.capture_ns) for f in run.earlier_frames]
    refined, _ = refine_motion(motion, olders, picture(ptz, run.capture_ns))
    return refined


def _case_modes(case: PredictionCase, modes: Sequence[str]) -> list[str]:
    chosen = list(case.modes if case.modes is not None else modes)
    if case.speed_m_s > 0 and "predictive" in chosen:
        chosen.insert(chosen.index("predictive") + 1, ROTATION_ONLY)
    return chosen


def _motion(case: PredictionCase, run: PredictionRun, plane: InspectionPlane) -> Motion | None:
    """The ground's prediction of where the cameras captured from, out of the simulated position history
    (and the rangefinder, when the case has one); None for a hovering vehicle."""
    if case.speed_m_s == 0:
        return None
    motion, why = run.positions.motion(
        ptz_capture_ns=run.capture_ns,
        omni_capture_ns=run.capture_ns,
        display_ns=run.display_ns,
        plane=plane,
        now_ns=run.display_ns,
    )
    if motion is None:
        raise RuntimeError(f"case {case.case}: the simulated positions give no motion ({why})")
    return motion


def _with_earlier(
    run: PredictionRun, scene: World, model: ZoomPinhole, focal_mm: float, size: tuple[int, int]
) -> PredictionRun:
    """``run`` with its earlier PTZ pictures rendered (the plane sweep's), at the composite's size: the
    sweep works at a third of it."""
    frames = tuple(
        Frame(render_ptz_fast(scene, model, q, focal_mm, size=size, centre=run.centre_at(t)), t, focal_mm)
        for t, q in run.earlier
    )
    return dataclasses.replace(run, earlier_frames=frames)


def case_frames(
    *,
    rig: RigConfig,
    world: World,
    cases: Iterable[PredictionCase],
    truth: RigConfig | None = None,
    size: tuple[int, int] = (960, 540),
    dynamics: GimbalDynamicsConfig | None = None,
    seed: int = 1,
    position_noise_m: float = POSITION_NOISE_M,
    progress: bool = True,
) -> Iterator[tuple[PredictionCase, PredictionRun, Image, Frame, Frame]]:
    """Each case's simulated run, the true view at display time, and the PTZ and omni frames captured
    (from where the vehicle was); a hovering vehicle's omni image is rendered once per world."""
    dyn = dynamics or GimbalDynamicsConfig()
    real = truth or rig
    ptz_model = real.ptz.model()
    worlds: dict[float, World] = {}
    still_omni: dict[float | None, Image] = {}
    rng = np.random.default_rng(seed)
    position_rng = np.random.default_rng([seed, 31])
    # The moving cases' noise has streams of its own too: their figures are the same whatever delays and
    # rates the hovering cases before them are run at.
    moving_rng, moving_positions = np.random.default_rng([seed, 7]), np.random.default_rng([seed, 13])
    case_list = list(cases)
    for case in tqdm(case_list, desc="eval prediction", unit="case", disable=not progress, file=sys.stderr):
        scene = world
        if case.plane_m is not None:
            scene = worlds.get(case.plane_m) or worlds.setdefault(
                case.plane_m, dataclasses.replace(world, plane=Plane(distance_m=case.plane_m))
            )
        imu, positions = (moving_rng, moving_positions) if case.speed_m_s > 0 else (rng, position_rng)
        if case.depth_error is not None:  # the same noise for every depth error of one trial
            imu, positions = (np.random.default_rng([seed, 11, case.trial, i]) for i in (0, 1))
        run = _simulate(case, dyn, imu, positions, position_noise_m)
        # The true view at T uses the true attitude and position; the histories hold noisy samples.
        # A scene with a plane: a view of the plane alone is one warp of its texture, as exact as the
        # pixel-by-pixel render (the same picture), 70 times quicker; anything else is rendered exactly.
        ptz_render = render_ptz_fast if scene.plane is not None else render_ptz
        true_view = ptz_render(scene, ptz_model, run.q_display, case.focal_display_mm, size=size)
        ptz = Frame(
            ptz_render(scene, ptz_model, run.q_capture, case.focal_capture_mm, centre=run.centre_capture),
            run.capture_ns,
            case.focal_capture_mm,
        )
        if case.depth_error is not None:
            run = _with_earlier(run, scene, ptz_model, case.focal_capture_mm, size)
        omni_at = run.centre_capture + real.omni.t_bo()
        if case.speed_m_s > 0:
            # The omni from where the vehicle was: on the grid (54 dB against the exact render).
            omni_image = render_omni_fast(scene, real.omni.camera(), real.omni.r_bo(), omni_at)
        elif case.plane_m in still_omni:
            omni_image = still_omni[case.plane_m]
        else:
            omni_image = still_omni.setdefault(
                case.plane_m, render_omni(scene, real.omni.camera(), real.omni.r_bo(), omni_at)
            )
        yield case, run, true_view, ptz, Frame(omni_image, run.capture_ns)
