"""systemd's notifications, heard on a real AF_UNIX datagram socket as systemd listens: a service says
READY=1 once up and WATCHDOG=1 with every health beat; the router does the same as a process."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from teleview.common import sd_notify
from teleview.common.service import ServiceBase
from teleview.harness.processes import LOOPBACK, Process, free_port


@pytest.fixture
def systemd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = tmp_path / "notify"
    sock.bind(str(path))
    sock.settimeout(10.0)
    monkeypatch.setenv(sd_notify.ENV, str(path))
    yield sock
    sock.close()


def heard(sock: socket.socket, wanted: str, within_s: float) -> list[str]:
    """What came until ``wanted`` did (or within_s ran out)."""
    got: list[str] = []
    deadline = time.monotonic() + within_s
    while wanted not in got and (left := deadline - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            got.append(sock.recv(4096).decode())
        except TimeoutError:
            break
    return got


def test_without_a_socket_nothing_is_sent(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(sd_notify.ENV, raising=False)
    assert sd_notify.notify("READY=1") is False


def test_the_watchdog_period_is_for_this_process_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WATCHDOG_USEC", "20000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    assert sd_notify.watchdog_s() == 20.0
    monkeypatch.setenv("WATCHDOG_PID", "1")
    assert sd_notify.watchdog_s() is None


class Beating(ServiceBase):
    def run(self, stop: threading.Event) -> None:
        self.open()
        self.announce_up()
        self.spawn(lambda: self.health_loop(0.05, lambda _n: None), "beat")
        stop.wait(10)
        self.close_base()


def test_a_service_says_ready_then_beats_then_stopping(systemd: socket.socket) -> None:
    stop = threading.Event()
    service = Beating("test", "uav1", connect=[], listen=[f"tcp/{LOOPBACK}:{free_port()}"])
    runner = threading.Thread(target=service.run, args=(stop,), daemon=True)
    runner.start()
    try:
        got = heard(systemd, "WATCHDOG=1", 10)
        assert got[0] == "READY=1" and got[-1] == "WATCHDOG=1", got
        assert heard(systemd, "WATCHDOG=1", 2)[-1] == "WATCHDOG=1"  # and again
    finally:
        stop.set()
        runner.join(10)
    assert "STOPPING=1" in heard(systemd, "STOPPING=1", 5)


def test_the_router_process_says_ready_and_beats(systemd: socket.socket) -> None:
    router = Process(["router", "--listen", f"tcp/{LOOPBACK}:{free_port()}"])
    try:
        got = heard(systemd, "READY=1", 30)
        assert "READY=1" in got, (got, router.tail())
        assert "WATCHDOG=1" in heard(systemd, "WATCHDOG=1", 5)
    finally:
        assert router.stop(15) == 0
    assert "STOPPING=1" in heard(systemd, "STOPPING=1", 5)
