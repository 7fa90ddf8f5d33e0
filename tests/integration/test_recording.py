"""MCAP round trip: record 5 s of the demo, replay it, and compare what arrives with what was recorded."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from teleview.common import messages, recording
from teleview.ground.record import recorded_bytes
from teleview.ground.video_decoder import StreamDecoder
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port

V = "uav1"
RECORD_S = 5  # s of the live system recorded
EXPECTED = {
    f"teleview/{V}/cam/ptz/h264": recording.COMPRESSED_VIDEO,  # the default encoding
    f"teleview/{V}/cam/omni/h264": recording.COMPRESSED_VIDEO,
    f"teleview/{V}/view/composite": recording.COMPRESSED_IMAGE,
    f"teleview/{V}/view/delayed": recording.COMPRESSED_IMAGE,
    f"teleview/{V}/gimbal/attitude": recording.FRAME_TRANSFORM,
    f"teleview/{V}/health/onboard": "teleview.Message",
    f"teleview/{V}/health/ground": "teleview.Message",
}


def consecutive_ports(n: int) -> int:
    while True:
        base = free_port()
        ok = True
        for i in range(n):
            with socket.socket() as s:
                try:
                    s.bind((LOOPBACK, base + i))
                except OSError:
                    ok = False
        if ok:
            return base


Recorded = dict[str, list[tuple[int, bytes, bytes | None]]]


def record_the_demo(out: Path) -> None:
    """Ten seconds of the demo's keys into ``out``, once every stream flows."""
    zport = consecutive_ports(3)
    demo = Process(
        [
            "demo",
            "--http",
            f"{LOOPBACK}:{free_port()}",
            "--zenoh-port",
            str(zport),
            "--gimbal-port",
            str(free_port(socket.SOCK_DGRAM)),
        ]
    )
    try:
        demo.wait_for(r"onboard uav1: up", 60)
        demo.wait_for(r"ground uav1: up", 60)
        # Every stream flowing before the ten seconds start: the first omni frame (3008x1504) can take
        # seconds to render on a loaded machine, and a recording without it would miss a key.
        probe = Probe([f"tcp/{LOOPBACK}:{zport}"])
        try:
            for key in (f"teleview/{V}/cam/omni/h264", f"teleview/{V}/cam/ptz/h264"):
                probe.watch(key)
                probe.wait_count(key, 1, 60)
        finally:
            probe.close()
        rec = Process(
            [
                "record",
                str(out),
                "--connect",
                f"tcp/{LOOPBACK}:{zport}",
                "--connect",
                f"tcp/{LOOPBACK}:{zport + 1}",
                "--duration",
                str(RECORD_S),
            ]
        )
        assert rec.wait(60) == 0
        rec.wait_for(r"teleview record: \d+ messages", 1)
    finally:
        assert demo.stop(30) == 0


def read_back(out: Path) -> Recorded:
    """The file read back with CRC checks on; every key is there with its Foxglove schema."""
    recorded: Recorded = {}
    with out.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema is not None and channel.message_encoding == "json"
            if channel.topic in EXPECTED:
                assert schema.name == EXPECTED[channel.topic], channel.topic
            payload, attachment = recorded_bytes(message.data)
            recorded.setdefault(channel.topic, []).append((message.log_time, payload, attachment))
            json.loads(message.data)
    assert set(EXPECTED) <= set(recorded), set(recorded)
    return recorded


def check_what_was_kept(recorded: Recorded) -> None:
    span = {k: (v[-1][0] - v[0][0]) / 1e9 for k, v in recorded.items()}
    assert RECORD_S - 1.0 <= span[f"teleview/{V}/gimbal/attitude"] <= RECORD_S + 0.5
    assert len(recorded[f"teleview/{V}/gimbal/attitude"]) >= 50 * RECORD_S
    # How many frames ten seconds hold is the machine's; what the recorder must do is keep what comes.
    # (The ground numbers its composite and delayed views in one sequence.)
    views = [f"teleview/{V}/view/composite", f"teleview/{V}/view/delayed"]
    for keys_, kind in (
        ([f"teleview/{V}/cam/ptz/h264"], messages.FrameHeader),
        (views, messages.CompositeHeader),
    ):
        seqs = sorted(messages.decode(a or b"", kind).seq for k in keys_ for _, _, a in recorded.get(k, []))
        assert len(seqs) >= 10, (keys_, len(seqs))
        # Frames are dropped rather than queued on a congested link (design §2), which a loaded machine's
        # loopback can be for a moment: a few may be missing, never many, never out of order.
        assert len(set(seqs)) == len(seqs), f"{keys_}: a frame recorded twice"
        assert len(seqs) >= 0.95 * (seqs[-1] - seqs[0] + 1), f"{keys_}: frames missing from the file"


def check_the_video_plays(recorded: Recorded) -> None:
    # The recorded video plays as Foxglove would play it: from its first keyframe, every access unit decodes.
    ptz = [
        (messages.decode(a or b"", messages.FrameHeader), p)
        for _, p, a in recorded[f"teleview/{V}/cam/ptz/h264"]
    ]
    decoder = StreamDecoder("ptz", lambda _reason: None)
    first_key = next(i for i, (h, _) in enumerate(ptz) if h.keyframe)
    pictures = [decoder.feed(h, p, size=(h.width, h.height)) for h, p in ptz[first_key:]]
    shown = [pic for pic in pictures if pic is not None]
    assert all(pic.shape == (1080, 1920, 3) for pic in shown)
    # A frame the loaded loopback dropped is a gap: the pictures up to the next keyframe are not shown.
    assert len(shown) == decoder.counts["decoded"] == len(pictures) - decoder.counts["skipped_waiting"]
    assert len(shown) >= 0.8 * len(pictures) and not decoder.counts["decode_errors"], decoder.stats()


def check_the_replay(out: Path, recorded: Recorded) -> None:
    # Replay onto a fresh Zenoh endpoint with a probe listening: same keys, counts, bytes and timing.
    rport = free_port()
    probe = Probe(listen=[f"tcp/{LOOPBACK}:{rport}"])
    for key in recorded:
        probe.watch(key)
    replayer = Process(["replay", str(out), "--connect", f"tcp/{LOOPBACK}:{rport}"])
    try:
        assert replayer.wait(60) == 0
        match = replayer.wait_for(r"teleview replay: (\d+) messages", 1)
        assert int(match.group(1)) == sum(len(v) for v in recorded.values())
        total = sum(len(v) for v in recorded.values())
        probe.wait_until(lambda: sum(probe.count(k) for k in recorded) >= total, 10, "every replayed message")
        for key, kept in recorded.items():
            got = probe.since(key, 0.0)
            assert len(got) == len(kept), key
            assert [(p, a) for _, p, a in got] == [(p, a) for _, p, a in kept], f"{key}: bytes differ"
        # Timing: arrival offsets follow the recorded log times.
        att = f"teleview/{V}/gimbal/attitude"
        rec_t = np.array([t for t, _, _ in recorded[att]], dtype=np.float64) / 1e9
        got_t = np.array([t for t, _, _ in probe.since(att, 0.0)])
        err = np.abs((got_t - got_t[0]) - (rec_t - rec_t[0]))
        # The median holds the recorded timing; the worst single message may meet a stall of the shared
        # machine (0.25 s was exceeded once in a full run).
        assert float(np.median(err)) < 0.02 and float(np.max(err)) < 0.5, (np.median(err), np.max(err))
    finally:
        probe.close()
        replayer.stop()


def test_record_replay_round_trip(tmp_path: Path) -> None:
    out = tmp_path / "demo.mcap"
    record_the_demo(out)
    recorded = read_back(out)
    check_what_was_kept(recorded)
    check_the_video_plays(recorded)
    check_the_replay(out, recorded)
