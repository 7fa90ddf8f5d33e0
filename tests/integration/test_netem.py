"""The latency-injection harness itself: profiles become toxics on both directions, an outage cuts the link
and the link comes back; ``teleview netem`` drives the same from the command line."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import pytest

from teleview.common.netem import PROFILES, NetemError, ToxiproxyServer, profile
from teleview.harness.processes import LOOPBACK, Process, free_port, proxied_link


@pytest.fixture
def echo() -> Iterator[int]:
    """A TCP echo server on loopback; its port."""
    server = socket.create_server((LOOPBACK, 0))
    port = server.getsockname()[1]
    stop = threading.Event()

    def serve() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            threading.Thread(target=pump, args=(conn,), daemon=True).start()

    def pump(conn: socket.socket) -> None:
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield port
    stop.set()
    thread.join(2)
    server.close()


def round_trip(port: int, payload: bytes = b"x" * 100) -> float:
    with socket.create_connection((LOOPBACK, port), timeout=10) as s:
        started = time.monotonic()
        s.sendall(payload)
        got = b""
        while len(got) < len(payload):
            chunk = s.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            got += chunk
        assert got == payload
        return time.monotonic() - started


def test_profiles_add_latency_both_ways_and_limit_bandwidth(toxiproxy: ToxiproxyServer, echo: int) -> None:
    link = proxied_link(toxiproxy, "echo", echo)
    port = int(link.listen.rsplit(":", 1)[1])
    assert round_trip(port) < 0.05
    link.apply(profile("custom", latency_ms=100))
    assert 0.2 <= round_trip(port) < 0.4  # 100 ms each way
    assert {t["stream"] for t in link.toxics()} == {"upstream", "downstream"}
    link.apply(profile("custom", rate_bytes_s=200_000))
    elapsed = round_trip(port, b"y" * 100_000)  # 100 KB at 200 KB/s, each way in turn or overlapped
    assert elapsed >= 0.4, elapsed
    link.apply(PROFILES["clean"])
    assert link.toxics() == [] and round_trip(port) < 0.05


def test_an_outage_cuts_the_link_until_it_is_back(toxiproxy: ToxiproxyServer, echo: int) -> None:
    link = proxied_link(toxiproxy, "echo-outage", echo)
    port = int(link.listen.rsplit(":", 1)[1])
    with socket.create_connection((LOOPBACK, port), timeout=5) as s:
        link.set_enabled(False)
        s.settimeout(5)
        try:
            s.sendall(b"hello")
            assert s.recv(10) == b""  # the open connection was cut
        except (ConnectionResetError, BrokenPipeError):
            pass
    with pytest.raises(OSError):
        round_trip(port)  # and new ones are refused
    link.set_enabled(True)
    assert round_trip(port) < 0.05


def test_bad_profiles_and_a_missing_server_name_the_problem() -> None:
    with pytest.raises(NetemError, match="unknown profile 'wifi-great'"):
        profile("wifi-great")
    with pytest.raises(NetemError, match="latency ms must not be negative"):
        profile("lte", latency_ms=-1)
    assert profile("lte", jitter_ms=0).describe() == "lte+: 60±0 ms each way, unlimited"
    with pytest.raises(NetemError, match="does not answer"):
        ToxiproxyServer(LOOPBACK, free_port(), binary="/bin/true").api.version()


def test_cli_runs_a_proxy_with_a_profile_and_takes_an_outage(toxiproxy: ToxiproxyServer, echo: int) -> None:
    listen = f"{LOOPBACK}:{free_port()}"
    proxy = Process(
        [
            "netem",
            "proxy",
            "--api",
            toxiproxy.api.url,
            "--link",
            f"cli={listen},{LOOPBACK}:{echo}",
            "--profile",
            "satcom",
        ]
    )
    try:
        proxy.wait_for(r"netem: cli .* satcom: 600±0 ms each way", 20)
        port = int(listen.rsplit(":", 1)[1])
        assert 1.2 <= round_trip(port) < 1.6
        outage = Process(["netem", "outage", "0.5", "--api", toxiproxy.api.url, "--link", "cli"])
        assert outage.wait(20) == 0
        outage.wait_for(r"netem: cli down for 0.5 s, up again", 1)
        assert 1.2 <= round_trip(port) < 1.6
    finally:
        assert proxy.stop() == 0
    assert "cli" not in toxiproxy.api.call("GET", "/proxies")  # the command removed what it made
