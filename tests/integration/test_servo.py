"""``teleview servo`` over Zenoh with the simulated arm, 2.5 s of vision dead time, from 100 mm and 15° off
the goal:

- from images: the simulated stereo camera eye-in-hand on the arm publishes side-by-side pairs 2.5 s late,
  in dimmer light than the target was taught in; the servo's image front end measures the pose. The Smith
  loop, its model delayed by each pose's measured age (capture to command: 2.5 s and what the machine
  took on top), converges (< 2 mm, < 0.5°, overshoot ≤ 5 %, also on a busy machine), the P loop beside
  it; when the pairs stop, the vision watchdog stops the arm within its timeout + 100 ms + one control
  period;
- from poses another service measured (``--vision pose``): the same, and a stop command with its reason.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np

from teleview.common import keys, messages
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, run_teleview

CELL = "cell1"
STATE = keys.servo_state(CELL)
HEALTH = keys.health(CELL, "servo")
# The image path measures each pair in ~60 ms on a shared 2-core machine that also runs the camera
# simulator; a 1 s timeout rides out a scheduling stall there. The watchdog's own bound is checked
# against whatever the timeout is.
IMAGE_VISION_TIMEOUT_S = 1.0


def counter(probe: Probe, name: str) -> int:
    """A counter of the servo's newest health (0 before the first); called with the probe's lock held or
    not."""
    samples = probe.samples[HEALTH]
    return 0 if not samples else int(messages.decode(samples[-1][1], messages.Health).commands.get(name, 0))


def state(probe: Probe) -> messages.ServoState:
    return messages.decode(probe.since(STATE, 0)[-1][1], messages.ServoState)


def teleview(*args: str) -> str:
    done = run_teleview(*args)
    assert done.returncode == 0, done.stderr
    return done.stdout


def taught_at_the_goal(tmp: Path) -> Path:
    """The teaching stage as a user runs it: a pair of the simulated cell at the goal, then teach."""
    pair, teach = tmp / "pair.png", tmp / "teach.yaml"
    teleview("stereo", "snapshot", "--pose", "0.3,0.1,0.4,0,0,0", "--out", str(pair))
    out = teleview(
        "servo",
        "teach",
        str(pair),
        "--side-by-side",
        "--at",
        "640,480",
        "--tcp",
        "0.3,0.1,0.4,0,0,0",
        "--out",
        str(teach),
    )
    assert "points from 1 pair(s)" in out
    return teach


def overshoot_pct(probe: Probe) -> float:
    states = [messages.decode(b, messages.ServoState) for _, b, _ in probe.since(STATE, 0)]
    start, goal_x = states[0].tcp[0], states[0].goal[0]
    return max(0.0, goal_x - min(s.tcp[0] for s in states)) / (start - goal_x) * 100


def run_from_images(tmp: Path, controller: str) -> tuple[Process, Process, Probe, float]:
    """The servo and the simulated stereo camera (light at 0.6 of the teaching's), until vision is in."""
    port = free_port()
    servo = Process(
        [
            "servo",
            "--listen",
            f"tcp/{LOOPBACK}:{port}",
            "--teach",
            str(taught_at_the_goal(tmp)),
            "--start-running",  # a simulated cell: it starts on vision's first pose
            "--controller",
            controller,
            "--vision-timeout",
            str(IMAGE_VISION_TIMEOUT_S),
        ]
    )
    camera = Process(
        [
            "stereo",
            "source",
            "--connect",
            f"tcp/{LOOPBACK}:{port}",
            "--vision-delay",
            "2.5",
            "--brightness",
            "0.6",
        ]
    )
    servo.wait_for("servo cell1: up", 60)
    camera.wait_for("stereo source cell1: up", 60)
    probe = Probe([f"tcp/{LOOPBACK}:{port}"])
    probe.watch(STATE)
    probe.watch(keys.servo_pose(CELL))
    probe.wait_count(STATE, 1, 10)
    start = state(probe)
    assert start.error_mm > 99 and start.error_deg > 14.9
    servo.wait_for("vision is in", 15)
    return servo, camera, probe, time.monotonic()


def wait_settled(probe: Probe, servo: Process, timeout: float, what: str) -> float:
    """:func:`settled_at`, waited for; on a timeout the servo's last lines and state say what happened."""
    try:
        probe.wait_until(lambda: settled_at(probe) is not None, timeout, what)
    except AssertionError as exc:
        tail = "\n".join(servo.lines[-15:])
        raise AssertionError(f"{exc}; last state {state(probe)}; the servo's last lines:\n{tail}") from None
    return settled_at(probe) or 0.0


def settled_at(probe: Probe, hold_s: float = 3.0) -> float | None:
    """When the arm came within 2 mm and 0.5° of the goal for good: the first state after the last one
    outside, once it has stayed in for ``hold_s``."""
    samples = [(t, messages.decode(b, messages.ServoState)) for t, b, _ in probe.since(STATE, 0)]
    outside = [t for t, s in samples if not (s.error_mm < 2.0 and s.error_deg < 0.5)]
    inside = [t for t, _ in samples if not outside or t > outside[-1]]
    if not inside or samples[-1][0] - inside[0] < hold_s:
        return None
    return inside[0]


def test_the_smith_loop_from_stereo_images(tmp_path: Path) -> None:
    servo, camera, probe, engaged = run_from_images(tmp_path, "smith")
    try:
        servo.wait_for("online correction \\(the light changed\\)", 5)
        settle = wait_settled(probe, servo, 40, "the Smith loop to settle")
        final, overshoot = state(probe), overshoot_pct(probe)
        rate = probe.count(keys.servo_pose(CELL)) / (time.monotonic() - engaged)
        print(
            f"Smith from images: within 2 mm and 0.5° for good {settle - engaged:.1f} s after vision came "
            f"in; 3 s later "
            f"{final.error_mm:.2f} mm, {final.error_deg:.3f}°, overshoot {overshoot:.1f} %; "
            f"{rate:.1f} poses/s from the pairs, each {final.vision_age_ms:.0f} ms old when taken (the "
            f"model's dead time {final.model_dead_time_ms:.0f} ms)"
        )
        assert final.error_mm < 2.0 and final.error_deg < 0.5 and overshoot <= 5.0
        # Of the 10 pairs/s, the servo measures the newest whenever it is done with one: all of them on an
        # idle machine, fewer on a busy one. Poses well within the vision timeout, whatever the load:
        assert final.stopped is None and rate >= 2.0 / IMAGE_VISION_TIMEOUT_S
        # The pairs are 2.5 s late plus what rendering, encoding, transfer and perception took; the model's
        # dead time is the age of the pose applied, which grows while it is held until the next one comes
        # (a pose arrived but not yet applied: the one before, a pair's period younger).
        age, model = final.vision_age_ms, final.model_dead_time_ms
        held_ms = IMAGE_VISION_TIMEOUT_S * 1000
        assert age is not None and model is not None and 2500 <= age < 2500 + held_ms
        assert age - 150 <= model <= age + held_ms
        line = servo.wait_for(
            "mm, [0-9.]+° from the goal; poses ([0-9]+) ms old \\(the model's t_m: ([0-9]+) ms, measured\\)",
            6,
        )
        assert int(line[1]) - 150 <= int(line[2]) <= int(line[1]) + held_ms
        # The camera stops: no valid pose any more, and the watchdog stops the arm.
        assert camera.stop(30) == 0
        silent = time.monotonic()
        probe.wait_until(lambda: state(probe).stopped is not None, 5, "the vision watchdog")
        took = time.monotonic() - silent
        stopped = state(probe).stopped or ""
        print(
            f"vision watchdog ({IMAGE_VISION_TIMEOUT_S} s): the arm stopped {took:.2f} s after the last pair "
            "was published"
        )
        # timeout + 100 ms + one control period (20 ms) + the state's period (100 ms) to see it
        assert stopped.startswith("vision watchdog") and took < IMAGE_VISION_TIMEOUT_S + 0.1 + 0.02 + 0.1
        servo.wait_for("servo: stop \\(vision watchdog", 1)
        counts = servo.wait_for(
            "stopped; so far ([0-9]+) pairs received, ([0-9]+) measured, ([0-9]+) poses", 2
        )
        received, measured, taken = int(counts[1]), int(counts[2]), int(counts[3])
        assert received >= measured >= taken > 20
        assert taken >= 0.9 * measured  # (nearly) every pair measured gave a pose
    finally:
        probe.close()
        camera.stop(30)
        assert servo.stop(30) == 0


def test_the_p_loop_from_stereo_images_beside_it(tmp_path: Path) -> None:
    """The baseline under the same dead time and images: its figures, for the comparison."""
    servo, camera, probe, engaged = run_from_images(tmp_path, "p")
    try:
        took = wait_settled(probe, servo, 60, "the P loop to settle") - engaged
        print(
            f"P from images: within 2 mm and 0.5° for good {took:.1f} s after vision came in, "
            f"overshoot so far {overshoot_pct(probe):.1f} %"
        )
        assert state(probe).stopped is None
    finally:
        probe.close()
        camera.stop(30)
        assert servo.stop(30) == 0


def test_servo_on_poses_converges_stops_on_command_and_on_a_silent_vision() -> None:
    port = free_port()
    servo = Process(
        ["servo", "--vision", "pose", "--listen", f"tcp/{LOOPBACK}:{port}", "--vision-timeout", "0.5"]
    )
    vision = Process(["servo-sim-vision", "--connect", f"tcp/{LOOPBACK}:{port}", "--vision-delay", "2.5"])
    probe = None
    try:
        servo.wait_for("servo cell1: up", 60)
        vision.wait_for("sim vision cell1: up", 60)
        probe = Probe([f"tcp/{LOOPBACK}:{port}"])
        probe.watch(STATE)
        probe.watch(HEALTH)
        probe.wait_count(STATE, 1, 10)
        start = state(probe)
        assert start.error_mm > 99 and start.error_deg > 14.9
        # Stopped until told: the poses come, and nothing moves.
        probe.wait_until(lambda: counter(probe, "poses") >= 5, 30, "poses reaching the stopped servo")
        assert counter(probe, "armed") == 0 and np.allclose(state(probe).tcp, start.tcp), state(probe)
        teleview("servo", "start", "--connect", f"tcp/{LOOPBACK}:{port}")  # as an operator starts it
        servo.wait_for("vision is in", 10)
        engaged = time.monotonic()
        probe.wait_until(
            lambda: state(probe).error_mm < 2.0 and state(probe).error_deg < 0.5,
            40,
            "the Smith loop to converge",
        )
        settle = time.monotonic()
        probe.wait_until(lambda: time.monotonic() - settle > 3, 5, "three seconds at the goal")
        xs = [messages.decode(b, messages.ServoState).tcp[0] for _, b, _ in probe.since(STATE, 0)]
        goal_x = start.goal[0]
        overshoot = max(0.0, goal_x - min(xs)) / (start.tcp[0] - goal_x) * 100
        final = state(probe)
        print(
            f"Smith over Zenoh: within 2 mm after {settle - engaged:.1f} s, then {final.error_mm:.2f} mm, "
            f"{final.error_deg:.3f}°, overshoot {overshoot:.1f} %"
        )
        assert final.error_mm < 2.0 and final.error_deg < 0.5 and overshoot <= 5.0 and final.stopped is None
        # Vision goes silent: the watchdog stops the arm.
        assert vision.stop(30) == 0
        silent = time.monotonic()
        probe.wait_until(lambda: state(probe).stopped is not None, 5, "the vision watchdog")
        stopped = state(probe).stopped or ""
        assert stopped.startswith("vision watchdog") and time.monotonic() - silent < 0.5 + 0.1 + 0.02 + 0.2
        servo.wait_for("servo: stop \\(vision watchdog", 1)
        # A stop command is obeyed with its reason.
        teleview("servo", "goal", "0.3,0.1,0.4,0,0,0", "--connect", f"tcp/{LOOPBACK}:{port}")
        teleview("servo", "stop", "--reason", "operator pressed stop", "--connect", f"tcp/{LOOPBACK}:{port}")
        probe.wait_until(
            lambda: "operator pressed stop" in (state(probe).stopped or ""), 5, "the stop command"
        )
    finally:
        if probe is not None:
            probe.close()
        vision.stop(30)
        assert servo.stop(30) == 0


def test_demo_runs_the_servo_cell_beside_the_display(tmp_path: Path) -> None:
    zport = free_port()
    demo = Process(
        [
            "demo",
            "--servo",
            "--servo-dir",
            str(tmp_path),
            "--http",
            f"{LOOPBACK}:{free_port()}",
            "--zenoh-port",
            str(zport),
            "--gimbal-port",
            str(free_port(socket.SOCK_DGRAM)),
            "--size",
            "320x180",
        ]
    )
    try:
        demo.wait_for("servo cell1: up", 60)
        demo.wait_for("stereo source cell1: up", 60)
        demo.wait_for("vision is in; servoing", 30)
        assert (tmp_path / "teach.yaml").is_file()
        probe = Probe([f"tcp/{LOOPBACK}:{zport + 2}"])
        try:
            probe.watch(STATE)
            probe.wait_count(STATE, 5, 10)
            assert state(probe).stopped is None, "\n".join(demo.lines[-20:])
        finally:
            probe.close()
    finally:
        assert demo.stop(30) == 0
