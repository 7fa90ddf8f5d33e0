"""A simulated operator doing one study run in-process, on a simulated clock: the gimbal's dynamics and
IMU, the camera's frames held back by the display delay, the ground's attitude history and compositor
(predictive, or the delayed picture), the operator seeing each displayed picture and moving the stick;
the red dot's true path on the task's plane, and the run's score."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from teleview.common.images import Image
from teleview.common.rig import RigConfig
from teleview.common.study_tasks import AcquisitionTask, TrackingTask, attitude_towards, cursor_on_plane
from teleview.ground.compositor import Compositor, Frame
from teleview.ground.history import AttitudeHistory
from teleview.ground.predict import InspectionPlane
from teleview.sim.gimbal_dynamics import GimbalDynamics, GimbalDynamicsConfig, measure
from teleview.sim.render import render_omni, render_ptz
from teleview.sim.world import World
from teleview.study.operators import Operator, OperatorModel
from teleview.study.scoring import RunResult, score_acquisition, score_tracking

NS = 1_000_000_000


@dataclass(frozen=True)
class SimSettings:
    """The simulated rig's clock: attitude, camera and display rates, picture sizes, the zoom."""

    distance_m: float = 3.0
    attitude_hz: float = 100.0
    camera_hz: float = 16.0  # seed 000's PTZ rate
    display_hz: float = 20.0
    camera_size: tuple[int, int] = (480, 270)
    display_size: tuple[int, int] = (320, 180)
    zoom_mm: float = 5.0
    full_stick_deg_s: float = 60.0


@dataclass(frozen=True)
class Condition:
    task: str  # tracking | acquisition
    delay_s: float
    prediction: bool
    start: str = "left"  # acquisition: the bullseye at the picture's bottom left or right


class Scene:
    """What every run of one world shares: the world, the omni picture (the body hovers still), the
    compositor."""

    def __init__(self, world: World, rig: RigConfig, settings: SimSettings) -> None:
        self.world, self.rig, self.settings = world, rig, settings
        self.omni = render_omni(world, rig.omni.camera(), rig.omni.r_bo(), rig.omni.t_bo())
        self.compositor = Compositor(rig, plane=InspectionPlane(distance_m=settings.distance_m))
        self.ptz = rig.ptz.model()


def start_attitude(
    condition: Condition, tracking: TrackingTask, acquisition: AcquisitionTask, distance: float
) -> tuple[float, float]:
    if condition.task == "tracking":
        return attitude_towards(tracking.start(), distance)
    return attitude_towards(acquisition.start(condition.start), distance)


#: The video is flowing before a run starts (its first picture is not the first the camera took).
PREROLL_S = 1.0


class _SimulatedRun:
    """One run's simulated rig: the gimbal, its IMU into the history, the camera's frames into the delay
    line, the display and the operator at the display rate."""

    def __init__(
        self,
        scene: Scene,
        condition: Condition,
        operator: Operator,
        start: tuple[float, float],
        rng: np.random.Generator,
    ) -> None:
        self.scene, self.condition, self.operator, self.rng = scene, condition, operator, rng
        self.gimbal = GimbalDynamics(GimbalDynamicsConfig(), yaw_deg=start[0], pitch_deg=start[1])
        self.history = AttitudeHistory(duration_s=condition.delay_s + PREROLL_S + 5.0)
        self.frames: deque[tuple[int, Image]] = deque()
        self.delay_ns = round(condition.delay_s * NS)
        self.path: list[tuple[float, float, float]] = []
        s = scene.settings
        self.camera_every = max(1, round(s.attitude_hz / s.camera_hz))
        self.display_every = max(1, round(s.attitude_hz / s.display_hz))

    def tick(self, i: int) -> bool:
        """Step ``i`` of the attitude clock (negative: before the run starts); True when a displayed
        picture was shown (and the dot's place recorded)."""
        s = self.scene.settings
        t_ns = round(i * NS / s.attitude_hz)
        state = self.gimbal.state()
        self.history.add(t_ns, *measure(state, self.rng, GimbalDynamicsConfig().imu_noise_deg))
        if i % self.camera_every == 0:
            image = render_ptz(self.scene.world, self.scene.ptz, state.q, s.zoom_mm, size=s.camera_size)
            self.frames.append((t_ns, image))
        shown = i >= 0 and i % self.display_every == 0
        if shown:
            self._display(t_ns)
            uv = cursor_on_plane(state.q, s.distance_m)
            self.path.append((t_ns / NS, float(uv[0]), float(uv[1])))
        self.gimbal.step(1.0 / s.attitude_hz)
        return shown

    def _display(self, t_ns: int) -> None:
        """The picture the display shows now (the newest frame old enough), seen by the operator."""
        s = self.scene.settings
        while len(self.frames) > 1 and self.frames[1][0] <= t_ns - self.delay_ns:
            self.frames.popleft()
        captured, image = self.frames[0]
        if captured > t_ns - self.delay_ns:
            return
        shown = self.scene.compositor.compose(
            mode="predictive" if self.condition.prediction else "delayed",
            ptz=Frame(image, captured, s.zoom_mm),
            omni=Frame(self.scene.omni, captured),
            gimbal=self.history,
            display_ns=t_ns,
            size=s.display_size,
            zoom_mm=s.zoom_mm,
        ).image
        yaw, pitch = self.operator.look(shown, t_ns / NS)
        most = s.full_stick_deg_s
        self.gimbal.command_rate(max(-most, min(most, yaw)), max(-most, min(most, pitch)))


def run(
    scene: Scene,
    condition: Condition,
    model: OperatorModel,
    *,
    tracking: TrackingTask,
    acquisition: AcquisitionTask,
    seed: int = 0,
) -> RunResult:
    """One run to its end: the task done, or past its adequate time by half again (then not done). The
    video flows for ``PREROLL_S`` plus the delay before the run starts, the gimbal still."""
    s = scene.settings
    rng = np.random.default_rng(seed)
    focal = scene.ptz.focal_px(s.zoom_mm) * s.display_size[0] / scene.ptz.width
    operator = Operator(model, focal, rng, task=condition.task)
    start = start_attitude(condition, tracking, acquisition, s.distance_m)
    sim = _SimulatedRun(scene, condition, operator, start, rng)
    limit = time_limit_s(condition, tracking, acquisition)
    first = -round((PREROLL_S + condition.delay_s) * s.attitude_hz)
    for i in range(first, round(limit * s.attitude_hz)):
        if sim.tick(i) and finished(condition, tracking, acquisition, sim.path):
            break
    focal_px = scene.ptz.focal_px(s.zoom_mm)
    return score(
        condition,
        sim.path,
        operator,
        tracking=tracking,
        acquisition=acquisition,
        settings=s,
        focal_px=focal_px,
    )


def time_limit_s(condition: Condition, tracking: TrackingTask, acquisition: AcquisitionTask) -> float:
    """How long a run may take: past its adequate time by half again (then it is not done)."""
    return 1.5 * (tracking.adequate_s if condition.task == "tracking" else acquisition.adequate_s)


def score(
    condition: Condition,
    path: list[tuple[float, float, float]],
    operator: Operator,
    *,
    tracking: TrackingTask,
    acquisition: AcquisitionTask,
    settings: SimSettings,
    focal_px: float,
) -> RunResult:
    """A finished run's score: the dot's ``path``, the operator's reversals and compensation; ``focal_px``
    the PTZ's (full size) at the run's zoom."""
    if condition.task == "tracking":
        return score_tracking(
            tracking,
            path,
            operator.reversals,
            settings.distance_m,
            focal_px,
            compensation=operator.compensation(),
        )
    return score_acquisition(acquisition, path, operator.reversals, compensation=operator.compensation())


def finished(
    condition: Condition,
    tracking: TrackingTask,
    acquisition: AcquisitionTask,
    path: list[tuple[float, float, float]],
) -> bool:
    """True when the run is over: the task done, or the dot off the plane."""
    t, u, v = path[-1]
    if math.isnan(u):
        return True  # lost: the dot left the plane
    if condition.task == "tracking":
        return tracking.done(np.array([u, v]))
    dwell = [p for p in path if p[0] >= t - acquisition.dwell_s]
    return t >= acquisition.dwell_s and all(
        acquisition.inside(np.array(p[1:]), acquisition.desired_m) for p in dwell
    )
