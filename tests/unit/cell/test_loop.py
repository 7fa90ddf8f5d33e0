"""The servo loop on the simulated arm, with 2.5 s of vision dead time: from 100 mm and 15° off the
desired pose the Smith loop converges (< 2 mm, < 0.5°, overshoot ≤ 5 %), the P loop's figures beside it;
with poses older than the nominal dead time the measured model keeps the overshoot within 5 %;
the vision watchdog, the workspace box and a protective stop each stop the arm with their reason."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from teleview.cell.loop import LoopSettings, ServoLoop
from teleview.cell.robot.base import Limits
from teleview.cell.robot.sim import SimRobot

DESIRED = np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0])
START = DESIRED + np.array([0.1, 0.0, 0.0, 0.0, 0.0, math.radians(15)])
VISION_HZ, DEAD_TIME = 10.0, 2.5


def run(
    controller: str,
    seconds: float = 60.0,
    *,
    dead_time: float = DEAD_TIME,
    jitter: float = 0.0,
    t_m: float | None = None,
) -> tuple[ServoLoop, SimRobot, np.ndarray]:
    """The loop on the simulated arm, its poses ``dead_time`` late (plus up to ``jitter``, uniformly)."""
    config = LoopSettings(controller=controller, dead_time="auto" if t_m is None else t_m)
    dt = 1.0 / config.control_hz
    robot = SimRobot(START, limits=Limits(speed=0.05, angular_speed=0.3, acceleration=0.25), dt=dt)
    loop = ServoLoop(robot, DESIRED, config)
    loop.start(START, 0.0)
    rng = np.random.default_rng(1)
    # Poses on their way through the vision pipeline, which ran before the loop started (arm at rest):
    # (when it arrives, when it was captured, the pose).
    in_flight: deque[tuple[float, float, np.ndarray]] = deque(
        (t + dead_time, t, START.copy()) for t in np.arange(-dead_time, 0, 1 / VISION_HZ)
    )
    trace = []
    for k in range(round(seconds * config.control_hz)):
        now = k * dt
        if k % round(config.control_hz / VISION_HZ) == 0:
            late = dead_time + jitter * rng.random()
            in_flight.append((max(now + late, in_flight[-1][0]), now, robot.tcp_pose()))
        while in_flight and in_flight[0][0] <= now:
            _, captured, pose = in_flight.popleft()
            loop.on_pose(pose, now, captured_at=captured)
        loop.step(now)
        trace.append(robot.tcp_pose())
    return loop, robot, np.array(trace)


def settled_s(trace: np.ndarray, hz: float = 50.0) -> float:
    """When the position error last left 2 mm, seconds."""
    out = np.flatnonzero(np.linalg.norm(trace[:, :3] - DESIRED[:3], axis=1) > 0.002)
    return 0.0 if not out.size else (out[-1] + 1) / hz


def figures(trace: np.ndarray) -> tuple[float, float, float]:
    """Final position error (mm), final angle error (°), overshoot of x past the target (% of the step)."""
    final = trace[-1]
    pos_mm = float(np.linalg.norm(final[:3] - DESIRED[:3]) * 1000)
    ang_deg = float(np.degrees(np.linalg.norm(final[3:] - DESIRED[3:])))
    overshoot = float(max(0.0, DESIRED[0] - trace[:, 0].min()) / 0.1 * 100)
    return pos_mm, ang_deg, overshoot


def test_the_smith_loop_converges_through_the_dead_time_and_the_p_loop_is_beside_it() -> None:
    loop, robot, trace = run("smith")
    pos_mm, ang_deg, overshoot = figures(trace)
    p_trace = run("p")[2]
    p_pos, p_ang, p_over = figures(p_trace)
    print(
        f"smith: {pos_mm:.2f} mm, {ang_deg:.3f}°, overshoot {overshoot:.1f} %, within 2 mm after "
        f"{settled_s(trace):.1f} s; P: {p_pos:.2f} mm, {p_ang:.3f}°, overshoot {p_over:.1f} %, within 2 mm "
        f"after {settled_s(p_trace):.1f} s"
    )
    assert pos_mm < 2.0 and ang_deg < 0.5 and overshoot <= 5.0
    assert loop.stops == [] and robot.peak_acceleration <= 0.25 + 1e-9


def test_a_dead_time_longer_than_the_nominal_one_is_followed_when_measured() -> None:
    """Poses 2.8-2.9 s old (a busy machine) against the nominal 2.5 s: the model delayed by each pose's
    measured age keeps the overshoot small; the fixed 2.5 s model overshoots."""
    auto_loop, _, auto = run("smith", dead_time=2.8, jitter=0.1)
    fixed_loop, _, fixed = run("smith", dead_time=2.8, jitter=0.1, t_m=2.5)
    auto_over, fixed_over = figures(auto)[2], figures(fixed)[2]
    print(
        f"poses 2.8-2.9 s old: overshoot {auto_over:.1f} % (measured t_m), {fixed_over:.1f} % (t_m = 2.5 s)"
    )
    assert figures(auto)[:2] < (2.0, 0.5) and auto_over <= 5.0
    assert fixed_over > 2 * auto_over and fixed_over > 5.0
    # The model's dead time is the applied pose's age: from its capture to the last step (20 ms periods).
    assert auto_loop.dead_time_s is not None and 2.8 <= auto_loop.dead_time_s < 3.0 + 0.02
    assert fixed_loop.dead_time_s == 2.5


def test_a_capture_time_the_clock_cannot_have_is_taken_as_t_d_old(caplog: pytest.LogCaptureFixture) -> None:
    loop = ServoLoop(SimRobot(START), DESIRED, LoopSettings())
    loop.start(START, 100.0)
    for now, captured in ((100.1, 97.4), (100.2, 100.5), (100.3, 80.0)):  # 2.7 s; the future; 20.3 s
        loop.on_pose(START, now, captured_at=captured)
        loop.step(now)
    assert loop.measured_at == pytest.approx(100.3 - loop.config.t_d)
    assert loop.dead_time_s == pytest.approx(loop.config.t_d)
    warnings = [r.getMessage() for r in caplog.records if "cannot be" in r.getMessage()]
    assert warnings == [
        "servo: a pose -300 ms old cannot be (clocks out of step?); taken as t_d = 2.50 s old"
    ]


def test_the_vision_watchdog_stops_within_one_period() -> None:
    config = LoopSettings(vision_timeout=0.1)
    robot = SimRobot(START, dt=1 / config.control_hz)
    loop = ServoLoop(robot, DESIRED, config)
    loop.start(START, 0.0)
    loop.on_pose(START, 0.0, captured_at=-2.5)
    period = 1 / config.control_hz
    k = 0
    while loop.stopped is None:
        loop.step(k * period)
        k += 1
        assert k < 100
    stopped_at, reason = loop.stops[0]
    assert reason.startswith("vision watchdog") and robot.stops == [reason]
    assert stopped_at - 0.1 <= period + 1e-9  # within one control period of the timeout
    assert loop.step(stopped_at + period) is None  # and stays stopped


def test_leaving_the_workspace_stops_with_its_reason() -> None:
    config = LoopSettings(workspace_max=(0.35, 0.8, 0.9))  # START is at x = 0.4
    robot = SimRobot(START, dt=1 / config.control_hz)
    loop = ServoLoop(robot, DESIRED, config)
    loop.start(START, 0.0)
    assert loop.step(0.0) is None and loop.stopped is not None and loop.stopped.startswith("workspace")


def test_unknown_controller_is_named() -> None:
    with pytest.raises(ValueError, match="'pid'"):
        ServoLoop(SimRobot(), DESIRED, LoopSettings(controller="pid"))
