"""Zenoh QoS on a real link: 300 KB frames published under ``DROP`` cross the ``wifi-good`` profile
(20±5 ms, 5 MB/s) without a loss, at a rate the link carries."""

from __future__ import annotations

import os
import threading
import time

from teleview.common.netem import PROFILES, ToxiproxyServer
from teleview.common.session import FRAMES, open_session, publisher
from teleview.harness.processes import LOOPBACK, Probe, free_port, proxied_link

KEY = "teleview/uav1/cam/ptz/jpeg"
FRAMES_SENT = 40
FRAME_BYTES = 300_000
RATE_HZ = 10.0  # 3 MB/s on a 5 MB/s link


def test_large_frames_cross_wifi_good_without_loss(toxiproxy: ToxiproxyServer) -> None:
    port = free_port()
    sender = open_session(listen=[f"tcp/{LOOPBACK}:{port}"])
    link = proxied_link(toxiproxy, "qos-wifi-good", port)
    link.apply(PROFILES["wifi-good"])
    receiver = Probe([link.endpoint])
    try:
        receiver.watch(KEY)
        pub = publisher(sender, KEY, FRAMES)
        # The subscription has to reach the sender before the count starts.
        matched = threading.Event()
        listener = pub.declare_matching_listener(lambda status: status.matching and matched.set())
        assert matched.wait(10), "the sender never saw the subscriber"
        listener.undeclare()
        clock = threading.Event()  # never set: a pacing clock
        started = time.monotonic()
        for i in range(FRAMES_SENT):
            payload = i.to_bytes(4, "big") + os.urandom(FRAME_BYTES - 4)
            due = started + i / RATE_HZ
            clock.wait(max(0.0, due - time.monotonic()))  # the camera's frame rate
            pub.put(payload)
        receiver.wait_count(KEY, FRAMES_SENT, 20)
        got = [int.from_bytes(p[:4], "big") for _, p, _ in receiver.since(KEY, 0)]
        sizes = {len(p) for _, p, _ in receiver.since(KEY, 0)}
        assert got == list(range(FRAMES_SENT)) and sizes == {FRAME_BYTES}
    finally:
        receiver.close()
        sender.close()
