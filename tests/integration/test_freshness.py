"""The demo's services compose with what they have received: omni fill within seconds of the first omni
frame, and the stages of every composite's age add up — also with a busy loop taking a core."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from teleview.common import keys, messages
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, free_ports

V = "uav1"
COMPOSITE = f"teleview/{V}/view/composite"
OMNI = keys.camera(V, "omni", "h264")
GROUND_HEALTH = keys.health(V, "ground")


@pytest.fixture
def busy_loop() -> Iterator[None]:
    """Half of a two-core machine taken, as a slower laptop would be; ended with the test."""
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        yield
    finally:
        hog.kill()
        hog.wait(5)


def _header(sample: tuple[float, bytes, bytes | None]) -> messages.CompositeHeader:
    return messages.decode(sample[2] or b"", messages.CompositeHeader)


@pytest.mark.usefixtures("busy_loop")
def test_omni_fill_follows_the_first_omni_frame_and_stages_add_up() -> None:
    zenoh = free_ports(3)
    demo = Process(
        [
            "demo",
            "--zenoh-port",
            str(zenoh),
            "--gimbal-port",
            str(free_port(socket.SOCK_DGRAM)),
            "--http",
            f"{LOOPBACK}:{free_port()}",
            # The ground's default size: composing it takes a slower machine 31 ms, a display loop at 60 Hz
            # that does not pace itself then leaves nothing for decoding.
            "--size",
            "1280x720",
        ]
    )
    onboard_side = Probe([f"tcp/{LOOPBACK}:{zenoh}"])
    ground_side = Probe([f"tcp/{LOOPBACK}:{zenoh + 1}"])
    try:
        onboard_side.watch(OMNI)
        ground_side.watch(COMPOSITE)
        first_omni = onboard_side.wait_until(lambda: onboard_side.count(OMNI) > 0, 120, "an omni frame")
        used = ground_side.wait_until(
            lambda: any(_header(s).omni_capture_ns is not None for s in ground_side.samples[COMPOSITE][-5:]),
            120,
            "a composite with the omni frame in it",
        )
        print(f"omni in the composite {used - first_omni:.2f} s after the first omni frame arrived")
        assert used - first_omni <= 3.0
        # What the ground says its clock-offset estimate can be off by (half the longest round trip it
        # averages; it only shrinks as quicker exchanges come): the stages are checked against that.
        ground_side.watch(GROUND_HEALTH)
        ground_side.wait_until(lambda: ground_side.count(GROUND_HEALTH) > 0, 10, "a ground health message")
        health = messages.decode(ground_side.samples[GROUND_HEALTH][-1][1], messages.Health)
        clock_error_ms = float(health.commands["clock_error_ms"])  # -1: no exchange has reached the ingest
        print(f"clock offset error bound {clock_error_ms:.2f} ms")
        assert 0 <= clock_error_ms < 50, health.commands
        t0 = time.monotonic()
        ground_side.wait_until(lambda: time.monotonic() - t0 >= 2.0, 30, "two seconds of composites")
        headers = [_header(s) for s in ground_side.since(COMPOSITE, t0)]
        assert len(headers) >= 10, len(headers)  # a stream flows (its rate is a benchmark figure)
        with_stages = [h for h in headers if h.ptz_stages_ms]
        assert len(with_stages) >= len(headers) * 0.9
        for h in with_stages:
            assert list(h.ptz_stages_ms) == list(messages.STAGES)
            total = sum(h.ptz_stages_ms.values())
            assert abs(total - (h.publish_ns - h.ptz_capture_ns) / 1e6) < 0.1 * len(messages.STAGES)
            assert 1 <= h.render_hz <= 60
        # One host, one clock: no stage runs backwards by more than the clock-offset estimate's error (and the
        # stages' rounding), for the frames mapped with the estimate the health stated or a better one.
        after_health = [h for h in with_stages if h.ptz_capture_ns >= health.stamp_ns]
        assert after_health, "no composite of frames captured after the health message"
        for h in after_health:
            assert min(h.ptz_stages_ms.values()) > -(clock_error_ms + 0.1), (h.ptz_stages_ms, clock_error_ms)
        assert any(h.omni_stages_ms for h in headers)
    finally:
        onboard_side.close()
        ground_side.close()
        assert demo.stop(30) == 0
