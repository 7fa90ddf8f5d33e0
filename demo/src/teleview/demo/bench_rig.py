"""What the live benchmarks (``bench demo``, ``bench motion-to-photon``) share: ``teleview demo`` as a
process on free loopback ports, its page in headless Chromium, percentiles."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from teleview.harness.browser import CHROMIUM, CHROMIUM_ARGS, normal_priority_for_children
from teleview.harness.processes import (
    LOOPBACK,
    Process,
    free_port,
    free_ports,
)

if TYPE_CHECKING:
    from playwright.sync_api import Page


@dataclass
class DemoProcess:
    """A running ``teleview demo`` and where to reach it."""

    demo: Process
    zenoh_port: int
    http_port: int

    @property
    def onboard_endpoint(self) -> str:
        return f"tcp/{LOOPBACK}:{self.zenoh_port}"

    @property
    def ground_endpoint(self) -> str:
        return f"tcp/{LOOPBACK}:{self.zenoh_port + 1}"


def start_demo(*, delay_s: float, size: str, rate_hz: float, extra_args: Sequence[str] = ()) -> DemoProcess:
    """``teleview demo`` started on free ports (Zenoh, HTTP, the simulated gimbal's UDP); not waited for."""
    zenoh_port, http = free_ports(3), free_port()
    demo = Process(
        [
            "demo",
            "--delay",
            str(delay_s),
            "--size",
            size,
            "--rate",
            str(rate_hz),
            "--http",
            f"{LOOPBACK}:{http}",
            "--zenoh-port",
            str(zenoh_port),
            "--gimbal-port",
            str(free_port(socket.SOCK_DGRAM)),
            *extra_args,
        ]
    )
    return DemoProcess(demo, zenoh_port, http)


@contextlib.contextmanager
def headless_page(url: str) -> Iterator[Page]:
    """The operator's page in headless Chromium, once it has painted a few frames."""
    from playwright.sync_api import sync_playwright  # noqa: PLC0415 - only the browser runs need it

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(url)
            page.wait_for_function("window.televiewStats.framesPainted > 5", timeout=60_000)
            # Chromium as root raises its display threads' priority; an operator's browser would be on
            # another machine, so here it gets no more than the services it shares the cores with.
            normal_priority_for_children("chromium")
            yield page
        finally:
            browser.close()


def pct(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile, to 0.1 (NaN for no values)."""
    return round(float(np.percentile(np.array(values, np.float64), q)), 1) if values else float("nan")
