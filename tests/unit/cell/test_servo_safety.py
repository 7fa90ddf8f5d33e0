"""The arm never moves unasked, tried as an operator and an attacker would, in-process over a real Zenoh
session on loopback: it starts stopped, a restarted servo waits for a new signed start (the old one is
another boot's), stale, repeated and frozen poses stop it, and a NaN goal or one outside the workspace is
refused while the service lives on."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import msgspec
import numpy as np
import pytest

from teleview.cell.robot.sim import SimRobot
from teleview.cell.service import ServoService
from teleview.common import keys, messages
from teleview.common.certs import make_certs
from teleview.common.clock import RemoteClock
from teleview.common.command_auth import CommandSigner, CommandVerifier
from teleview.common.sections import ServoConfig
from teleview.harness.processes import LOOPBACK, Probe, free_port

CELL = "cell1"
GOAL = np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0])
START = np.array([0.4, 0.1, 0.4, 0.0, 0.0, 0.2])
CONFIG = ServoConfig(cell=CELL, controller="p", vision_timeout=0.3)
POSE = (0.4, 0.1, 0.4, 0.0, 0.0, 0.2)


@dataclass
class Cell:
    endpoint: str
    probe: Probe
    robot: SimRobot
    signer: CommandSigner
    ca: Path


@pytest.fixture
def cell(tmp_path: Path) -> Iterator[Cell]:
    certs = make_certs(tmp_path / "certs", ["operator1"])
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    probe = Probe(listen=[endpoint])
    yield Cell(endpoint, probe, SimRobot(START), CommandSigner(*certs.hosts["operator1"]), certs.ca_cert)
    probe.close()


def servo(c: Cell, **kwargs: object) -> ServoService:
    verifier = CommandVerifier(c.ca, frozenset({"operator1"}))
    settings = msgspec.structs.replace(CONFIG, **kwargs)
    service = ServoService(settings, c.robot, GOAL, connect=[c.endpoint], verifier=verifier)
    service.start()
    return service


class Poses:
    """Vision: the arm's pose, stamped now, 50 times a second, until stopped."""

    def __init__(self, c: Cell) -> None:
        self.c, self.stop, self.sent = c, threading.Event(), 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(0.02):
            pose = tuple(float(v) for v in self.c.robot.tcp_pose())
            msg = messages.ServoPose(capture_ns=time.time_ns(), pose=pose)  # type: ignore[arg-type]
            self.c.probe.put(keys.servo_pose(CELL), messages.encode(msg))
            self.sent += 1

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)


def servo_clock(c: Cell) -> RemoteClock:
    """The servo's clock and boot, once it has answered."""
    clock = RemoteClock(keys.clock(CELL))
    assert clock.reach(c.probe.session, 10.0), "the servo's clock never answered"
    return clock


def start_command(c: Cell, **fields: object) -> tuple[bytes, bytes]:
    """A start, signed for the servo's clock and boot as the operator's server signs it."""
    clock = servo_clock(c)
    data = messages.encode(messages.ServoCommand(action="start", source="test", **fields))  # type: ignore[arg-type]
    return data, c.signer.attachment(keys.servo_cmd(CELL), data, receiver=clock)


def until(what: str, predicate: object, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():  # type: ignore[operator]
        assert time.monotonic() < deadline, what
        time.sleep(0.01)  # polls state of this process's own service


def test_it_starts_stopped_and_a_restart_waits_for_a_new_signed_start(cell: Cell) -> None:
    poses = Poses(cell)
    service = servo(cell)
    try:
        until("poses reaching the servo", lambda: service.poses >= 20)
        assert not service.armed and not service.engaged
        assert np.allclose(cell.robot.tcp_pose(), START), "the arm moved without a start"
        data, signed = start_command(cell)
        cell.probe.put(keys.servo_cmd(CELL), data, attachment=signed)
        until("the start", lambda: service.engaged)
        until("the arm moving", lambda: not np.allclose(cell.robot.tcp_pose(), START, atol=1e-4))
    finally:
        service.close()
    moved_to = cell.robot.tcp_pose()
    again = servo(cell)  # restarted mid-servo (systemd's Restart=on-failure)
    try:
        until("poses reaching the restarted servo", lambda: again.poses >= 20)
        cell.probe.put(keys.servo_cmd(CELL), data, attachment=signed)  # the old start, replayed
        until("the replay refused", lambda: again.refused["other_boot"] == 1)
        assert not again.armed and np.allclose(cell.robot.tcp_pose(), moved_to, atol=1e-6)
        data, signed = start_command(cell)
        cell.probe.put(keys.servo_cmd(CELL), data, attachment=signed)
        until("the new start", lambda: again.engaged)
    finally:
        again.close()
        poses.close()


def test_a_replayed_pose_stops_the_arm_at_once_and_frozen_poses_within_the_watchdog(cell: Cell) -> None:
    poses = Poses(cell)
    service = servo(cell, start_running=True)
    try:
        until("engaged", lambda: service.engaged)
        # A pose recorded a moment ago, played again: its stamp is before the last one taken.
        old = messages.ServoPose(capture_ns=time.time_ns() - 200_000_000, pose=POSE)
        sent = time.monotonic()
        cell.probe.put(keys.servo_pose(CELL), messages.encode(old))
        until("the stop", lambda: service.loop.stopped is not None)
        replay_stop_s = time.monotonic() - sent
        assert replay_stop_s < 0.1 + 0.05
        assert "at or before the last" in (service.loop.stopped or ""), service.loop.stopped
        assert service.pose_faults["repeated_stamp"] >= 1
        data, signed = start_command(cell)
        cell.probe.put(keys.servo_cmd(CELL), data, attachment=signed)
        until("engaged again", lambda: service.engaged and service.loop.stopped is None)
        poses.close()  # vision freezes
        frozen = time.monotonic()
        until("the watchdog", lambda: service.loop.stopped is not None)
        frozen_stop_s = time.monotonic() - frozen
        print(f"a replayed pose stopped the arm in {replay_stop_s * 1000:.0f} ms; frozen poses in "
              f"{frozen_stop_s:.3f} s (the watchdog {CONFIG.vision_timeout:g} s)")  # fmt: skip
        assert frozen_stop_s < CONFIG.vision_timeout + 0.1 + 0.05
        assert (service.loop.stopped or "").startswith("vision watchdog")
    finally:
        poses.close()
        service.close()


def test_a_pose_older_than_the_most_it_takes_stops_the_arm(cell: Cell) -> None:
    poses = Poses(cell)
    service = servo(cell, start_running=True, max_pose_age=0.5)
    try:
        until("engaged", lambda: service.engaged)
        poses.close()
        stale = messages.ServoPose(capture_ns=time.time_ns() - 2_000_000_000, pose=POSE)
        cell.probe.put(keys.servo_pose(CELL), messages.encode(stale))
        until("the stop", lambda: service.pose_faults["too_old"] == 1)
        assert "s old" in (service.loop.stopped or ""), service.loop.stopped
    finally:
        poses.close()
        service.close()


def test_a_nan_goal_and_one_outside_the_workspace_are_refused_and_the_service_lives(cell: Cell) -> None:
    service = servo(cell)
    try:
        rejected = service.rejected
        nan = msgspec.msgpack.encode(
            {"schema": list(messages.SCHEMA), "action": "start", "goal": [float("nan")] * 6}
        )
        clock = servo_clock(cell)
        cell.probe.put(
            keys.servo_cmd(CELL),
            nan,
            attachment=cell.signer.attachment(keys.servo_cmd(CELL), nan, receiver=clock),
        )
        until("the NaN goal refused", lambda: service.rejected == rejected + 1)
        data, signed = start_command(cell, goal=(2.0, 0.0, 0.4, 0.0, 0.0, 0.0))  # 2 m out: beyond the box
        cell.probe.put(keys.servo_cmd(CELL), data, attachment=signed)
        until("the far goal refused", lambda: service.refused["goal_outside_workspace"] == 1)
        assert not service.armed and np.allclose(service.goal, GOAL)
        data, signed = start_command(cell)  # and it still takes a good one
        cell.probe.put(keys.servo_cmd(CELL), data, attachment=signed)
        until("a good start", lambda: service.armed)
    finally:
        service.close()
