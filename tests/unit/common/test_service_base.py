"""The service skeleton on a real loopback session: its liveliness token and health reach a peer, its
threads end and its entities go at close, and it says "up" and "stopped"."""

from __future__ import annotations

import logging
import threading

import pytest

from teleview.common import keys
from teleview.common.service import ServiceBase
from teleview.harness.processes import LOOPBACK, Probe, free_port


class Ticker(ServiceBase):
    def __init__(self, port: int) -> None:
        super().__init__("ticker", "cell7", listen=[f"tcp/{LOOPBACK}:{port}"])
        self.ticks = 0
        self.loop_ended = threading.Event()

    def start(self) -> None:
        session = self.open()
        self.declare(session.declare_subscriber(keys.servo_cmd(self.entity), lambda _s: None))
        self.spawn(self._health, "ticker-health")
        self.announce_up("ticking")

    def _health(self) -> None:
        self.health_loop(0.05, self._tick)
        self.loop_ended.set()

    def _tick(self, n: int) -> None:
        self.ticks = n
        self.publish_health(b"tick %d" % n)

    def close(self) -> None:
        self.close_base()


def test_the_skeleton_opens_reports_and_closes_in_order(caplog: pytest.LogCaptureFixture) -> None:
    port = free_port()
    service = Ticker(port)
    health = keys.health("cell7", "ticker")
    with caplog.at_level(logging.INFO, logger="teleview.ticker"):
        service.start()
        probe = Probe([f"tcp/{LOOPBACK}:{port}"])
        try:
            probe.watch(health)
            probe.wait_count(health, 3, 10)  # health at its period
            token = probe.session.liveliness().get(health, timeout=5)
            assert [r.ok.key_expr for r in token if r.ok is not None] == [health]
        finally:
            probe.close()
        service.close()
    assert service.loop_ended.is_set() and service.session is None and not service._declared
    lines = [r.getMessage() for r in caplog.records]
    assert any(line.startswith("ticker cell7: up (listen ") and "ticking" in line for line in lines), lines
    assert lines[-1] == "ticker cell7: stopped"


def test_a_bad_entity_id_is_refused_before_anything_opens() -> None:
    with pytest.raises(ValueError, match="id 'a/b'"):
        ServiceBase("ticker", "a/b")
