"""The vehicle's pose end to end (issue 31): a pymavlink autopilot on UDP, ``teleview onboard`` reading it
on a link of its own, ``body/pose`` on Zenoh, and ``teleview ground`` predicting each composite through
the vehicle's motion; and bad poses refused, counted, and the view only turned while they come."""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from pymavlink import mavutil

from teleview.common import keys, messages
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port

V = "uav1"
COMPOSITE = keys.view(V, "composite")
HEALTH = keys.health(V, "ground")
SPEED = 0.4  # m/s east
START = (1.0, -0.3, -5.0)  # where the vehicle is at the peer's boot (NED, m)
PLANE_AHEAD_M = 6.0  # the surface's distance north of the origin: the rangefinder reads it less x
SLOW = 40.0


@dataclass
class Autopilot:
    """A scripted autopilot: drifting east at :data:`SPEED`, its position sent as ``LOCAL_POSITION_NED``
    (``ODOMETRY`` once ``odometry`` is set, its velocity in the body frame of a vehicle yawed 90°), a
    rangefinder's ``DISTANCE_SENSOR`` at 10 Hz; the boot clock starts at ``t0_ns`` (this host's)."""

    conn: mavutil.mavfile
    t0_ns: int
    odometry: bool = False
    sent: int = 0

    def truth(self, t_ns: int) -> np.ndarray:
        t = (t_ns - self.t0_ns) / 1e9
        return np.array([START[0], START[1] + SPEED * t, START[2]])

    def run(self, stop: threading.Event, seconds: float) -> None:
        mav = self.conn.mav
        deadline = time.monotonic() + seconds
        i = 0
        while not stop.is_set() and time.monotonic() < deadline:  # bounded by count of time
            now = time.time_ns()
            boot_ms = (now - self.t0_ns) // 1_000_000
            p = self.truth(self.t0_ns + boot_ms * 1_000_000)
            if self.odometry:
                q = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]  # yawed 90°: forward is east
                cov = [0.0001, 0, 0, 0, 0, 0, 0.0001, 0, 0, 0, 0, 0.0001] + [0.0] * 9
                mav.odometry_send(
                    boot_ms * 1000, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mavutil.mavlink.MAV_FRAME_BODY_FRD,
                    *map(float, p), q, SPEED, 0.0, 0.0, 0.0, 0.0, 0.0, cov, [math.nan] * 21,
                )  # fmt: skip
            else:
                mav.local_position_ned_send(boot_ms, *map(float, p), 0.0, SPEED, 0.0)
            if i % 5 == 0:
                distance_cm = round((PLANE_AHEAD_M - p[0]) * 100)
                mav.distance_sensor_send(boot_ms, 10, 4000, distance_cm, 0, 1, 0, 0)
            self.sent += 1
            i += 1
            stop.wait(0.02)


@pytest.fixture
def autopilot(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Autopilot, int]]:
    monkeypatch.setenv("MAVLINK20", "1")  # ODOMETRY is a MAVLink 2 message
    port = free_port(socket.SOCK_DGRAM)
    conn = mavutil.mavlink_connection(
        f"udpin:{LOOPBACK}:{port}", source_system=1, source_component=1, dialect="common"
    )
    try:
        yield Autopilot(conn, time.time_ns()), port
    finally:
        conn.close()


def headers(probe: Probe, since: float) -> list[messages.CompositeHeader]:
    return [messages.decode(a or b"", messages.CompositeHeader) for _, _, a in probe.since(COMPOSITE, since)]


def wait_for(
    probe: Probe, since: float, ok: Callable[[messages.CompositeHeader], bool], what: str, n: int = 20
) -> list[messages.CompositeHeader]:
    """``n`` composites since ``since`` for which ``ok`` holds."""
    probe.wait_until(lambda: sum(ok(h) for h in headers(probe, since)) >= n, SLOW, what)
    return [h for h in headers(probe, since) if ok(h)]


def tracked(autopilot: Autopilot, h: messages.CompositeHeader) -> float:
    """How far the composite's predicted position is from where the autopilot was then (m)."""
    assert h.position_m is not None
    return float(np.linalg.norm(np.asarray(h.position_m) - autopilot.truth(h.display_ns + h.ahead_ns)))


def test_the_ground_predicts_through_the_autopilot_pose_and_refuses_bad_ones(
    autopilot: tuple[Autopilot, int],
) -> None:
    pilot, port = autopilot
    onboard_port, ground_port = free_port(), free_port()
    onboard = Process(
        ["onboard", "--listen", f"tcp/{LOOPBACK}:{onboard_port}", "--autopilot", f"udp:{LOOPBACK}:{port}",
         "--ptz-fps", "10", "--omni-fps", "5"]
    )  # fmt: skip
    ground = Process(["ground", "--connect", f"tcp/{LOOPBACK}:{onboard_port}",
                      "--listen", f"tcp/{LOOPBACK}:{ground_port}", "--size", "320x180"])  # fmt: skip
    stop = threading.Event()
    sender = None
    probe = None
    try:
        onboard.wait_for("onboard uav1: up", 60)
        assert pilot.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=30) is not None  # its own link
        sender = threading.Thread(target=pilot.run, args=(stop, 120.0), daemon=True)
        sender.start()
        ground.wait_for("ground uav1: up", 60)
        probe = Probe([f"tcp/{LOOPBACK}:{ground_port}"])
        probe.watch(COMPOSITE)
        probe.watch(HEALTH)

        # LOCAL_POSITION_NED and the rangefinder: the view moved through the plane it reads.
        since = time.monotonic()
        got = wait_for(
            probe,
            since,
            lambda h: h.translation == "rangefinder",
            "composites through the rangefinder's plane",
        )
        errors = [tracked(pilot, h) for h in got]
        print(f"LOCAL_POSITION_NED: predicted centre within {max(errors) * 100:.1f} cm of the sent positions")
        assert max(errors) < 0.01, errors
        assert all(h.plane_m == pytest.approx(PLANE_AHEAD_M - START[0], abs=0.05) for h in got)
        assert all(h.speed_m_s == pytest.approx(SPEED, abs=0.01) for h in got)

        # ODOMETRY, its velocity in the body frame of a vehicle facing east.
        pilot.odometry = True
        since = time.monotonic()
        got = wait_for(
            probe, since + 0.5, lambda h: h.translation == "rangefinder", "composites from odometry"
        )
        errors = [tracked(pilot, h) for h in got]
        print(f"ODOMETRY: predicted centre within {max(errors) * 100:.1f} cm of the sent positions")
        assert max(errors) < 0.01, errors
        assert all(h.speed_m_s == pytest.approx(SPEED, abs=0.01) for h in got)

        # Bad poses on the bus: each refused with its reason, and the view only turned meanwhile.
        for bad in bad_poses(pilot):
            since = time.monotonic()
            probe.session.put(keys.body_pose(V), bad)
            wait_for(
                probe,
                since,
                lambda h: h.translation.startswith("refused: "),
                "a rotation-only composite",
                n=1,
            )
        wanted = {"pose_rejected_pose_malformed", "pose_rejected_jump", "pose_rejected_absurd",
                  "pose_rejected_future", "pose_rejected_bad_range"}  # fmt: skip
        probe.wait_until(lambda: wanted <= set(last_health(probe)), SLOW, f"health counts {wanted}")
        since = time.monotonic()
        wait_for(
            probe, since, lambda h: h.translation == "rangefinder", "predicted through the plane again", n=5
        )
    finally:
        stop.set()
        if sender is not None:
            sender.join(5)
        if probe is not None:
            probe.close()
        codes = {"ground": ground.stop(), "onboard": onboard.stop()}
        assert codes == {"ground": 0, "onboard": 0}, "\n".join(ground.lines[-40:])


def last_health(probe: Probe) -> dict[str, float | int | str]:
    got = probe.since(HEALTH, 0.0)
    return {} if not got else messages.decode(got[-1][1], messages.Health).gimbal


def bad_poses(pilot: Autopilot) -> list[bytes]:
    """A NaN position, a 1 km jump 10 ms on, a position 20 km off, a pose an hour ahead, a zero range
    (beside a good position: the range alone is bad)."""
    now = time.time_ns()
    x, y, z = map(float, pilot.truth(now))
    v = (0.0, SPEED, 0.0)

    def pose(t_ns: int, position: tuple[float, float, float], **rest: float | int) -> bytes:
        return messages.encode(messages.BodyPose(capture_ns=t_ns, position=position, velocity=v, **rest))  # type: ignore[arg-type]

    return [
        pose(now, (math.nan, 0.0, 0.0)),
        pose(now + 10_000_000, (x + 1000.0, y, z)),
        pose(now, (20_000.0, 0.0, 0.0)),
        pose(now + 3600 * 10**9, (x, y, z)),
        pose(now, (x, y, z), range_m=0.0, range_ns=now),
    ]
