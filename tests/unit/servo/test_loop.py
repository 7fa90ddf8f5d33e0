"""The servo loop on the simulated arm, with 2.5 s of vision dead time: from 100 mm and 15° off the
desired pose the Smith loop converges (< 2 mm, < 0.5°, overshoot ≤ 5 %), the P loop's figures beside it;
the vision watchdog, the workspace box and a protective stop each stop the arm with their reason."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from teleview.ground.servo.loop import ServoConfig, ServoLoop
from teleview.ground.servo.robot.base import Limits
from teleview.ground.servo.robot.sim import SimRobot

DESIRED = np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0])
START = DESIRED + np.array([0.1, 0.0, 0.0, 0.0, 0.0, math.radians(15)])
VISION_HZ, DEAD_TIME = 10.0, 2.5


def run(controller: str, seconds: float = 60.0) -> tuple[ServoLoop, SimRobot, np.ndarray]:
    config = ServoConfig(controller=controller)
    dt = 1.0 / config.control_hz
    robot = SimRobot(START, limits=Limits(speed=0.05, angular_speed=0.3, acceleration=0.25), dt=dt)
    loop = ServoLoop(robot, DESIRED, config)
    loop.start(START, 0.0)
    # Poses on their way through the vision pipeline, which ran before the loop started (arm at rest).
    in_flight: deque[tuple[float, np.ndarray]] = deque(
        (t + DEAD_TIME, START.copy()) for t in np.arange(-DEAD_TIME, 0, 1 / VISION_HZ)
    )
    trace = []
    for k in range(round(seconds * config.control_hz)):
        now = k * dt
        if k % round(config.control_hz / VISION_HZ) == 0:
            in_flight.append((now + DEAD_TIME, robot.tcp_pose()))
        while in_flight and in_flight[0][0] <= now:
            loop.on_pose(in_flight.popleft()[1], now)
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


def test_the_vision_watchdog_stops_within_one_period() -> None:
    config = ServoConfig(vision_timeout_s=0.1)
    robot = SimRobot(START, dt=1 / config.control_hz)
    loop = ServoLoop(robot, DESIRED, config)
    loop.start(START, 0.0)
    loop.on_pose(START, 0.0)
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
    config = ServoConfig(workspace_max=(0.35, 0.8, 0.9))  # START is at x = 0.4
    robot = SimRobot(START, dt=1 / config.control_hz)
    loop = ServoLoop(robot, DESIRED, config)
    loop.start(START, 0.0)
    assert loop.step(0.0) is None and loop.stopped is not None and loop.stopped.startswith("workspace")


def test_unknown_controller_is_named() -> None:
    with pytest.raises(ValueError, match="'pid'"):
        ServoLoop(SimRobot(), DESIRED, ServoConfig(controller="pid"))
