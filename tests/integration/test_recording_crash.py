"""A recording survives the recorder's crash: ``teleview record`` SIGKILLed after 10 s leaves a file that
``teleview replay`` plays, holding every message received up to 1 s before the kill; and ``record``
does not overwrite a file it was not told to."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import zenoh

from teleview.common import keys, messages
from teleview.common.recording import Recorded, read_messages
from teleview.ground.record import recorded_bytes
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, run_teleview

V = "uav1"
KEY = keys.health(V, "test")
RATE_HZ = 50.0


def publish(
    pub: zenoh.Publisher, stop: threading.Event, sent: list[tuple[int, float]], ten_s: threading.Event
) -> None:
    """Numbered messages at 50 Hz, each noted with when it went; ``ten_s`` once 10 s of them went."""
    seq = 0
    while not stop.wait(1 / RATE_HZ):
        seq += 1
        pub.put(messages.encode(messages.Health(seq=seq, service="test", stamp_ns=time.time_ns())))
        sent.append((seq, time.monotonic()))
        if sent[-1][1] - sent[0][1] >= 10.0:
            ten_s.set()


def test_a_killed_recorder_leaves_a_file_that_replays_up_to_a_second_before_the_kill(tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    port = free_port()
    probe = Probe(listen=[f"tcp/{LOOPBACK}:{port}"])
    record = Process(["record", str(out), "--connect", f"tcp/{LOOPBACK}:{port}"])
    stop, sent, subscribed, ten_s = threading.Event(), [], threading.Event(), threading.Event()
    pub = probe.session.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK)
    listener = pub.declare_matching_listener(lambda status: status.matching and subscribed.set())
    publisher = threading.Thread(target=publish, args=(pub, stop, sent, ten_s), daemon=True)
    try:
        record.wait_for("recording teleview/uav1", 60)
        assert subscribed.wait(30), "the recorder's subscriber never reached the publisher"
        publisher.start()
        assert ten_s.wait(60), "10 s of messages"
        os.killpg(record.proc.pid, signal.SIGKILL)
        killed = time.monotonic()
        assert record.wait(10) == -signal.SIGKILL
    finally:
        stop.set()
        if publisher.is_alive():
            publisher.join(5)
        listener.undeclare()
        pub.undeclare()
        probe.close()
        record.stop(5)
    read = Recorded(out)
    got = {
        messages.decode(recorded_bytes(m.data)[0], messages.Health).seq
        for _, channel, m in read_messages(out, read)
        if channel.topic == KEY
    }
    assert read.cut  # no footer: the recorder never finished it
    wanted = [seq for seq, at in sent if at <= killed - 1.0]
    newest = max((at for seq, at in sent if seq in got), default=killed)
    print(f"SIGKILL after 10 s: {len(got)} of {len(sent)} messages sent are in the cut file, all "
          f"{len(wanted)} sent up to 1 s before the kill among them; the newest kept was sent "
          f"{killed - newest:.2f} s before the kill")  # fmt: skip
    assert wanted and set(wanted) <= got, f"{len(set(wanted) - got)} of {len(wanted)} missing"
    replay = run_teleview("replay", str(out), "--speed", "0", "--listen", f"tcp/{LOOPBACK}:{free_port()}")
    assert replay.returncode == 0, replay.stderr
    assert f"'{KEY}': {len(got)}" in replay.stderr and "cut short" in replay.stderr, replay.stderr


def test_record_does_not_overwrite_a_file_without_force(tmp_path: Path) -> None:
    out = tmp_path / "kept.mcap"
    out.write_bytes(b"a recording of someone's")
    refused = run_teleview("record", str(out), "--duration", "1")
    assert refused.returncode == 2 and "--force" in refused.stderr, refused.stderr
    assert out.read_bytes() == b"a recording of someone's"
