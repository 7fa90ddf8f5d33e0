"""``teleview sim-gimbal`` and ``teleview onboard`` as real processes on loopback, seen from Zenoh."""

from __future__ import annotations

import itertools
import math
import socket
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from teleview.common import annexb, keys, messages
from teleview.common.geometry import euler_from_quat
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port
from teleview.onboard.gimbal.mavlink_link import MavlinkLink, load_signing_key

V = "uav1"


def yaw_deg(sample: messages.AttitudeSample) -> float:
    return math.degrees(euler_from_quat(np.array(sample.q))[0])


def attitudes(probe: Probe, since: float = 0.0) -> list[tuple[float, messages.AttitudeSample]]:
    return [
        (t, messages.decode(p, messages.AttitudeSample))
        for t, p, _ in probe.since(keys.gimbal_attitude(V), since)
    ]


def health(probe: Probe) -> messages.Health:
    key = keys.health(V, "onboard")
    if not probe.count(key):
        probe.wait_count(key, 1, 5.0)
    _, payload, _ = probe.since(key, 0.0)[-1]
    return messages.decode(payload, messages.Health)


def command(yaw: float, pitch: float = 0.0, *, mode: str = "rate") -> bytes:
    return messages.encode(messages.GimbalCommand(sent_ns=time.time_ns(), mode=mode, yaw=yaw, pitch=pitch))  # type: ignore[arg-type]


class Rig:
    """sim-gimbal + onboard, and a probe session connected to the onboard service."""

    def __init__(
        self, tmp: Path, *, key: str | None = None, config: str | None = None, gimbal: bool = True
    ) -> None:
        self.udp = free_port(socket.SOCK_DGRAM)
        self.zport = free_port()
        self.key_file = None
        if key is not None:
            self.key_file = tmp / "gimbal.key"
            self.key_file.write_text(key)
        self.gimbal: Process | None = None
        if gimbal:
            self.gimbal = self.start_gimbal()
        args = ["onboard", "--listen", f"tcp/{LOOPBACK}:{self.zport}"]
        if gimbal:
            args += ["--gimbal", f"udp:{LOOPBACK}:{self.udp}"]
        if self.key_file is not None:
            args += ["--signing-key", str(self.key_file)]
        if config is not None:
            path = tmp / "rig.yaml"
            path.write_text(config)
            args += ["--config", str(path)]
        self.onboard = Process(args)
        self.onboard.wait_for(r"onboard uav1: up", 60)
        self.probe = Probe([f"tcp/{LOOPBACK}:{self.zport}"])
        for key_expr in (
            keys.camera(V, "ptz", "h264"),
            keys.camera(V, "omni", "h264"),
            keys.gimbal_attitude(V),
            keys.health(V, "onboard"),
        ):
            self.probe.watch(key_expr)

    def start_gimbal(self) -> Process:
        args = ["sim-gimbal", "--listen", f"udp:{LOOPBACK}:{self.udp}", "--lag-s", "0.02"]
        if self.key_file is not None:
            args += ["--signing-key", str(self.key_file)]
        proc = Process(args)
        proc.wait_for(r"sim-gimbal: listening", 30)
        return proc

    def close(self) -> dict[str, int]:
        self.probe.close()
        codes = {"onboard": self.onboard.stop()}
        if codes["onboard"] != 0:
            print("\n".join(self.onboard.lines[-80:]))
        if self.gimbal is not None:
            codes["sim-gimbal"] = self.gimbal.stop()
        return codes


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    assert r.close() == {"onboard": 0, "sim-gimbal": 0}


def test_streams_rates_commands_and_watchdog(rig: Rig) -> None:
    p = rig.probe
    ptz, omni, att = keys.camera(V, "ptz", "h264"), keys.camera(V, "omni", "h264"), keys.gimbal_attitude(V)
    p.wait_count(ptz, 1, 60)
    p.wait_count(omni, 1, 60)
    p.wait_count(att, 1, 30)
    t0 = time.monotonic()
    p.wait_until(lambda: time.monotonic() - t0 >= 3.0 and p.count(ptz) > 0, 10, "3 s of streams")
    window = time.monotonic() - t0
    rates = {k: len(p.since(k, t0)) / window for k in (ptz, omni, att)}
    # Frame rates are the machine's (``teleview bench onboard``); here: every stream flows, in order, and
    # a frame the encoder did not get to is counted as a drop, never lost unnoticed.
    assert rates[ptz] >= 3 and rates[omni] >= 1, rates
    assert rates[att] >= 50, rates  # the gimbal's 100 Hz is light work, and it goes first
    for key, size in ((ptz, (1920, 1080)), (omni, (3008, 1504))):
        headers = [messages.decode(a or b"", messages.FrameHeader) for _, _, a in p.since(key, t0)]
        stamps = [h.capture_ns for h in headers]
        assert all(b > a for a, b in itertools.pairwise(stamps)), f"{key}: capture times not monotonic"
        seqs = [h.seq for h in headers]  # numbered as encoded; a congested link drops some (design §2)
        assert len(seqs) >= 0.95 * (seqs[-1] - seqs[0] + 1), f"{key}: frames lost between encoder and us"
        assert {(h.width, h.height) for h in headers} == {size}
        assert all(h.schema == messages.SCHEMA and h.codec == "h264" for h in headers)  # the default
        for (_, data, _), h in zip(p.since(key, t0), headers, strict=True):  # what the header says is so
            if h.repeat:  # the still camera's picture again: no bytes, the number of the picture repeated
                assert data == b"" and h.crc32 is None and not h.keyframe
                continue
            assert annexb.starts_with_start_code(data) and h.keyframe == annexb.is_keyframe(data, "h264")
            assert h.crc32 == zlib.crc32(data)
    assert all(
        h.focal_mm == 5.0
        for h in (messages.decode(a or b"", messages.FrameHeader) for _, _, a in p.since(ptz, t0))
    )
    stamps = [s.capture_ns for _, s in attitudes(p, t0)]
    assert all(b > a for a, b in itertools.pairwise(stamps)), "attitude capture times not monotonic"
    h = health(p)
    assert h.gimbal["state"] == "up" and float(h.gimbal["attitude_hz"]) >= 50
    # Health is a snapshot of the last two seconds; the rates the probe received are the acceptance above.
    assert float(h.cameras["ptz"]["fps"]) > 0 and float(h.cameras["ptz"]["encode_ms_p50"]) > 0
    for name in ("ptz", "omni"):  # every captured frame published or counted (a snapshot: one in hand)
        c = h.cameras[name]
        accounted = int(c["published"]) + int(c["drops"]) + int(c["skipped"])
        assert 0 <= int(c["captured"]) - accounted <= 2, c
    assert "drops" in h.cameras["omni"]

    # A rate command: the attitude stream shows the motion at once. How soon is the machine's figure
    # (about 30 ms here, most of it the gimbal's 50 ms lag reaching 0.3°; 143 ms once beside a busy
    # loop); the bound holds it well inside the command watchdog's 500 ms.
    yaw0 = yaw_deg(attitudes(p)[-1][1])
    sent = time.monotonic()
    p.put(keys.gimbal_cmd(V), command(60.0))
    moved = p.wait_until(lambda: abs(yaw_deg(attitudes(p)[-1][1]) - yaw0) > 0.3, 2.0, "the gimbal to move")
    assert moved - sent <= 0.4, f"attitude showed the command after {(moved - sent) * 1000:.0f} ms"

    # Keep commanding for a while as a stick would, then stop: the watchdog stops the gimbal.
    for _ in range(10):
        last = time.monotonic()
        p.put(keys.gimbal_cmd(V), command(60.0))
        p.wait_until(lambda last=last: time.monotonic() - last >= 0.05, 1.0, "the next stick period")
    last_command = time.monotonic()
    stopped = p.wait_until(
        lambda: abs(math.degrees(attitudes(p)[-1][1].rate[2])) < 3.0, 3.0, "the gimbal to stop"
    )
    assert stopped - last_command <= 0.5 + 0.1, (
        f"stopped {(stopped - last_command) * 1000:.0f} ms after the last command"
    )
    assert stopped - last_command >= 0.4, "stopped before the watchdog time: something else stopped it"


def test_bad_commands_are_counted_and_the_service_carries_on(rig: Rig) -> None:
    p = rig.probe
    cmd_key = keys.gimbal_cmd(V)
    p.wait_count(keys.camera(V, "ptz", "h264"), 1, 60)
    wrong_schema = messages.encode(messages.GimbalCommand(schema=(9, 0), sent_ns=0, yaw=1.0))
    for payload in (
        b"\x00garbage\xff",
        wrong_schema,
        command(1000.0),
        command(0.0, 80.0, mode="angle"),
        b"x" * 70000,
    ):
        p.put(cmd_key, payload)
    p.put(cmd_key, messages.encode(messages.GimbalCommand(sent_ns=0, zoom_mm=99.0)))

    def counted() -> bool:
        c = health(p).commands
        return (
            c.get("rejected_malformed", 0) >= 1
            and c.get("rejected_schema", 0) >= 1
            and c.get("rejected_out_of_range", 0) >= 3
            and c.get("rejected_too_large", 0) >= 1
        )

    p.wait_until(counted, 5.0, "the rejected commands in health")
    # A flood of keyframe requests (and one that is not a request): a keyframe at most every 0.25 s,
    # the rest counted, the stream going on.
    ptz = keys.camera(V, "ptz", "h264")
    flood_from = time.monotonic()
    request = messages.encode(messages.KeyframeRequest(sent_ns=time.time_ns(), reason="test flood"))
    for _ in range(200):
        p.put(keys.keyframe_request(V, "ptz"), request)
    p.put(keys.keyframe_request(V, "ptz"), b"\x00not a request")
    p.wait_until(
        lambda: (
            int(health(p).cameras["ptz"]["keyframe_requests"]) >= 200
            and int(health(p).commands.get("rejected_keyframe_malformed", 0)) >= 1
        ),
        10.0,
        "the keyframe requests counted",
    )
    cams = health(p).cameras["ptz"]
    assert int(cams["keyframe_requests_limited"]) >= int(cams["keyframe_requests"]) - 20, cams
    flood_frames = [messages.decode(a or b"", messages.FrameHeader) for _, _, a in p.since(ptz, flood_from)]
    assert any(h.keyframe for h in flood_frames)  # the first request was honoured
    assert sum(h.keyframe for h in flood_frames) <= 2 + (time.monotonic() - flood_from) / 0.25
    n = p.count(keys.camera(V, "ptz", "h264"))
    p.wait_count(keys.camera(V, "ptz", "h264"), n + 10, 5.0)  # still streaming
    # A valid zoom command changes the zoom stamped on PTZ frames.
    p.put(cmd_key, messages.encode(messages.GimbalCommand(sent_ns=0, zoom_mm=12.0)))
    p.wait_until(
        lambda: (
            messages.decode(
                p.since(keys.camera(V, "ptz", "h264"), 0)[-1][2] or b"", messages.FrameHeader
            ).focal_mm
            == 12.0
        ),
        5.0,
        "frames at the new zoom",
    )


def test_clock_queryable_answers_onboard_time(rig: Rig) -> None:
    t0 = time.time_ns()
    replies = list(
        rig.probe.session.get(
            keys.clock(V), payload=messages.encode(messages.ClockRequest(sent_ns=t0)), timeout=5
        )
    )
    t3 = time.time_ns()
    assert len(replies) == 1 and replies[0].ok is not None
    reply = messages.decode(replies[0].ok.payload.to_bytes(), messages.ClockReply)
    assert reply.request_sent_ns == t0
    assert t0 <= reply.received_ns <= reply.replied_ns <= t3  # same host: one clock


def test_signing_refuses_the_wrong_key(tmp_path: Path) -> None:
    r = Rig(tmp_path, key="correct horse battery staple")
    try:
        p = r.probe
        p.wait_count(keys.gimbal_attitude(V), 10, 30)
        yaw0 = yaw_deg(attitudes(p)[-1][1])
        intruder = MavlinkLink(
            bind=(LOOPBACK, 0),
            peer=(LOOPBACK, r.udp),
            system_id=66,
            component_id=1,
            key=load_signing_key_from_text(tmp_path, "wrong key"),
        )
        unsigned = MavlinkLink(bind=(LOOPBACK, 0), peer=(LOOPBACK, r.udp), system_id=67, component_id=1)
        for _ in range(20):
            for link in (intruder, unsigned):
                link.send(
                    link.mav.gimbal_manager_set_pitchyaw_encode(0, 0, 0, 0, math.nan, math.nan, 0.0, 1.0)
                )
        assert r.gimbal is not None
        mark = len(r.gimbal.lines)
        r.gimbal.wait_for(r'"bad_signature": 20.*"unsigned": 20', 5, after=mark)
        after = attitudes(p)[-1][1]
        assert abs(yaw_deg(after) - yaw0) < 0.5, "a peer with the wrong key moved the gimbal"
        # The onboard service, holding the right key, still commands it.
        p.put(keys.gimbal_cmd(V), command(60.0))
        p.wait_until(
            lambda: abs(yaw_deg(attitudes(p)[-1][1]) - yaw0) > 1.0, 2.0, "the signed command to move it"
        )
        assert health(p).gimbal["signed"] == 1
        intruder.close()
        unsigned.close()
    finally:
        assert r.close() == {"onboard": 0, "sim-gimbal": 0}


def load_signing_key_from_text(tmp: Path, text: str) -> bytes:
    path = tmp / "other.key"
    path.write_text(text)
    return load_signing_key(path)


MISSING_CAMERA = """
onboard:
  ptz: {type: v4l2, device: /dev/video-teleview-missing}
  omni: {type: sim, fps: 15}
"""


def test_missing_camera_retries_while_the_rest_works(tmp_path: Path) -> None:
    r = Rig(tmp_path, config=MISSING_CAMERA)
    try:
        missing = r"ptz: V4L2 device /dev/video-teleview-missing does not exist"
        r.onboard.wait_for(rf"camera ptz: unavailable \({missing}\); retrying in 0\.5 s", 10)
        r.onboard.wait_for(r"camera ptz: unavailable .*retrying in 1\.0 s", 10)
        r.onboard.wait_for(r"camera ptz: unavailable .*retrying in 2\.0 s", 10)
        r.probe.wait_count(keys.camera(V, "omni", "h264"), 10, 60)
        r.probe.wait_count(keys.gimbal_attitude(V), 50, 30)
        assert r.probe.count(keys.camera(V, "ptz", "h264")) == 0
        r.probe.wait_until(lambda: r.probe.count(keys.health(V, "onboard")) > 0, 5, "health")
        assert "unavailable" in str(health(r.probe).cameras["ptz"]["state"])
    finally:
        assert r.close() == {"onboard": 0, "sim-gimbal": 0}


def test_silent_gimbal_shows_in_health_and_reconnects(rig: Rig) -> None:
    p = rig.probe
    p.wait_count(keys.gimbal_attitude(V), 10, 30)
    assert rig.gimbal is not None
    assert rig.gimbal.stop() == 0
    p.wait_until(lambda: health(p).gimbal["state"] == "lost", 6.0, "health to report the link lost")
    rig.onboard.wait_for(r"gimbal link lost", 1)
    rig.gimbal = rig.start_gimbal()
    n = p.count(keys.gimbal_attitude(V))
    p.wait_count(keys.gimbal_attitude(V), n + 50, 10)
    p.wait_until(lambda: health(p).gimbal["state"] == "up", 5.0, "health to report the link up again")
