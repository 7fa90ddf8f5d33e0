"""``teleview servo`` over Zenoh with the simulated arm and the simulated vision publishing the arm's pose
2.5 s late: from 100 mm and 15° off, the Smith loop converges (< 2 mm, < 0.5°, overshoot ≤ 5 %); a stop
command stops it with its reason; when vision goes silent the watchdog stops the arm."""

from __future__ import annotations

import socket
import time

from teleview.common import keys, messages
from teleview.common.testing import LOOPBACK, Probe, Process, free_port

CELL = "cell1"
STATE = keys.servo_state(CELL)


def state(probe: Probe) -> messages.ServoState:
    return messages.decode(probe.since(STATE, 0)[-1][1], messages.ServoState)


def test_servo_over_zenoh_converges_stops_on_command_and_on_a_silent_vision() -> None:
    port = free_port()
    servo = Process(["servo", "--listen", f"tcp/{LOOPBACK}:{port}", "--vision-timeout", "0.5"])
    vision = Process(["servo-sim-vision", "--connect", f"tcp/{LOOPBACK}:{port}", "--delay", "2.5"])
    probe = None
    try:
        servo.wait_for("servo cell1: up", 60)
        vision.wait_for("sim vision cell1: up", 60)
        probe = Probe([f"tcp/{LOOPBACK}:{port}"])
        probe.watch(STATE)
        probe.wait_count(STATE, 1, 10)
        start = state(probe)
        assert start.error_mm > 99 and start.error_deg > 14.9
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
        probe.put(keys.servo_cmd(CELL), messages.encode(messages.ServoCommand(action="start", source="test")))
        probe.put(
            keys.servo_cmd(CELL),
            messages.encode(
                messages.ServoCommand(action="stop", source="test", reason="operator pressed stop")
            ),
        )
        probe.wait_until(
            lambda: "operator pressed stop" in (state(probe).stopped or ""), 5, "the stop command"
        )
    finally:
        if probe is not None:
            probe.close()
        vision.stop(30)
        assert servo.stop(30) == 0


def test_demo_runs_the_servo_cell_beside_the_display() -> None:
    zport = free_port()
    demo = Process(
        [
            "demo",
            "--servo",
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
        demo.wait_for("vision is in; servoing", 30)
        probe = Probe([f"tcp/{LOOPBACK}:{zport + 2}"])
        try:
            probe.watch(STATE)
            probe.wait_count(STATE, 5, 10)
            assert state(probe).stopped is None
        finally:
            probe.close()
    finally:
        assert demo.stop(30) == 0


def test_the_p_loop_over_zenoh_beside_it() -> None:
    """The baseline under the same dead time: its figures, for the comparison (it converges, slower)."""
    port = free_port()
    servo = Process(["servo", "--listen", f"tcp/{LOOPBACK}:{port}", "--controller", "p"])
    vision = Process(["servo-sim-vision", "--connect", f"tcp/{LOOPBACK}:{port}", "--delay", "2.5"])
    probe = None
    try:
        servo.wait_for("servo cell1: up", 60)
        probe = Probe([f"tcp/{LOOPBACK}:{port}"])
        probe.watch(STATE)
        probe.wait_count(STATE, 1, 10)
        servo.wait_for("vision is in", 10)
        engaged = time.monotonic()
        probe.wait_until(lambda: state(probe).error_mm < 2.0, 60, "the P loop to come within 2 mm")
        took = time.monotonic() - engaged
        start = messages.decode(probe.since(STATE, 0)[0][1], messages.ServoState)
        xs = [messages.decode(b, messages.ServoState).tcp[0] for _, b, _ in probe.since(STATE, 0)]
        overshoot = max(0.0, start.goal[0] - min(xs)) / (start.tcp[0] - start.goal[0]) * 100
        print(f"P over Zenoh: within 2 mm after {took:.1f} s, overshoot so far {overshoot:.1f} %")
        assert state(probe).stopped is None
    finally:
        if probe is not None:
            probe.close()
        vision.stop(30)
        assert servo.stop(30) == 0
