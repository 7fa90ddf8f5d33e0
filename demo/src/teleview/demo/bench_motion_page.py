"""``teleview bench motion-to-photon --path page``: key presses on a page that composes the view itself
(WebGL2 on SwiftShader here), from the page's key event to the first frame it draws that the key turned.

On the composite, that is the first frame drawn after the key whose attitude follows a rate command in
the key's direction (the page's own stick, or the ground's once it has heard the command): the page draws
it at its next refresh, whatever the gimbal and the video are doing. On the delayed view (``P``), the
first frame whose picture's capture yaw is 0.3° off where it stood: the display delay and more. Each run
also reports the page's own frame interval over the same presses, which the composite's figures are
measured against. The ground composes nothing meanwhile (no view is watched)."""

from __future__ import annotations

import itertools
import math
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from teleview.common import keys, messages
from teleview.common.geometry import euler_from_quat
from teleview.demo.bench_motion_figures import (
    MOVED_DEG,
    SHOWN_WITHIN_S,
    STILL_DEG,
    STILL_S,
    PressTimes,
    RunFigures,
    View,
    summarize,
)
from teleview.demo.bench_paths import webgl_page
from teleview.demo.bench_rig import DemoProcess, pct
from teleview.harness.processes import Probe

if TYPE_CHECKING:
    from playwright.sync_api import Page

DIRECTION = {"ArrowLeft": -1.0, "ArrowRight": 1.0}


@contextmanager
def composing_page(url: str, size: tuple[int, int]) -> Iterator[Page]:
    """The operator's page composing the view itself (a RuntimeError saying why if it does not)."""
    with webgl_page(url, size) as page:
        if page.evaluate("window.televiewStats.path") != "page":
            reason = page.evaluate("window.televiewStats.pathReason")
            raise RuntimeError(f"the page does not compose here: {reason}")
        yield page


class PagePresses:
    """Presses on one composing page; the probe hears the gimbal's attitude and the operator's commands."""

    def __init__(self, live: DemoProcess, operator_endpoint: str, page: Page, vehicle: str) -> None:
        self.page = page
        self.attitude, self.cmd = keys.gimbal_attitude(vehicle), keys.gimbal_cmd(vehicle)
        self.probe = Probe([live.onboard_endpoint, operator_endpoint])
        for key in (self.attitude, self.cmd):
            self.probe.watch(key)
        self._hold = threading.Event()  # never set: the key's hold time

    def close(self) -> None:
        self.probe.close()

    def show(self, view: View) -> None:
        if self.page.evaluate("window.televiewStats.lastView") != view:
            self.page.keyboard.press("p")
            self.page.wait_for_function(f"window.televiewStats.lastView === '{view}'", timeout=10_000)

    def _still(self, wait_s: float) -> float:
        """Until the gimbal has stood still for ``wait_s`` and the page's last frames agree: their yaw."""
        deadline = time.monotonic() + 30.0
        tick = threading.Event()  # never set: how often it looks
        while time.monotonic() < deadline:
            now = time.time_ns()
            samples = [
                messages.decode(b, messages.AttitudeSample)
                for _, b, _ in self.probe.since(self.attitude, 0.0)
            ]
            window = [s for s in samples if s.capture_ns >= now - int(wait_s * 1e9)]
            yaws = [_yaw(s.q) for s in window]
            paints = self.page.evaluate("window.televiewStats.paints.slice(-10)")
            drawn = [p["yawDeg"] for p in paints if "follows" in p]  # the page's own frames
            if (
                len(yaws) >= 5
                and drawn
                and max(yaws) - min(yaws) <= STILL_DEG
                and max(drawn) - min(drawn) <= STILL_DEG
            ):
                return statistics.fmean(drawn)
            tick.wait(0.05)
        raise AssertionError("the gimbal and the page did not stand still within 30 s")

    def press(self, key: str, view: View, hold_s: float, delay_s: float) -> PressTimes:
        out = PressTimes(key)
        ref = self._still(STILL_S + (delay_s if view == "delayed" else 0.0))
        self.probe.forget(time.monotonic() - 5.0)
        before = self.page.evaluate("window.televiewStats.lastKeyAtMs")
        self.page.keyboard.down(key)
        self._hold.wait(hold_s)
        self.page.keyboard.up(key)
        key_ms = self.page.evaluate("window.televiewStats.lastKeyAtMs")
        if key_ms is None or key_ms == before:
            out.missed = "the page did not handle the key"
            return out
        out.key_ns = key_ns = int(key_ms * 1e6)
        if view == "composite":  # drawn with a command in the key's direction
            find = (
                "([t, d]) => window.televiewStats.paints.find(p => p.view === 'composite' && p.paintNs >= t"
                " && p.command && p.command[0] * d > 0)"
            )
            arg: list[float] = [key_ns, DIRECTION[key]]
        else:  # the delayed picture itself moved
            find = (
                "([t, ref, moved]) => window.televiewStats.paints.find(p => p.view === 'delayed'"
                " && p.paintNs >= t && Math.abs(((p.yawDeg - ref + 540) % 360) - 180) > moved)"
            )
            arg = [key_ns, ref, MOVED_DEG]
        from playwright.sync_api import TimeoutError as PlaywrightTimeout  # noqa: PLC0415

        try:
            self.page.wait_for_function(find, arg=arg, timeout=(SHOWN_WITHIN_S + delay_s) * 1000, polling=20)
        except PlaywrightTimeout:
            out.missed = f"the page drew no frame the key turned within {SHOWN_WITHIN_S + delay_s:g} s"
            return out
        record = self.page.evaluate(find, arg)
        out.points = {"operator": self._sent(key_ns), "paint": int(record["paintNs"])}
        return out

    def _sent(self, key_ns: int) -> int | None:
        commands = (messages.decode(b, messages.GimbalCommand) for _, b, _ in self.probe.since(self.cmd, 0.0))
        return next((c.sent_ns for c in commands if c.sent_ns >= key_ns), None)

    def frame_interval_ms(self, since_ns: int) -> float:
        """The median interval between the frames the page drew since ``since_ns``."""
        times = sorted(
            p["paintNs"] / 1e6
            for p in self.page.evaluate("window.televiewStats.paints")
            if p["paintNs"] >= since_ns
        )
        return pct([b - a for a, b in itertools.pairwise(times)], 50)


def _yaw(q: tuple[float, float, float, float]) -> float:
    return math.degrees(euler_from_quat(np.asarray(q))[0])


def page_runs(
    live: DemoProcess,
    operator_endpoint: str,
    *,
    delay_s: float,
    presses: int,
    hold_s: float,
    size: tuple[int, int],
    vehicle: str,
    progress: Callable[[str], None],
) -> list[RunFigures]:
    """The composite's presses, and with a delay the delayed view's, on a composing page."""
    runs = []
    with composing_page(live.demo.page_url(), size) as page:
        session = PagePresses(live, operator_endpoint, page, vehicle)
        try:
            for view in ["composite", "delayed"] if delay_s > 0 else ["composite"]:
                session.show(view)  # type: ignore[arg-type]
                label = f"delay {delay_s:g} s, page {view}"
                session.press("ArrowRight", view, hold_s, delay_s)  # type: ignore[arg-type]
                started = time.time_ns()
                done = []
                for i in range(presses):
                    key = "ArrowLeft" if i % 2 == 0 else "ArrowRight"
                    done.append(session.press(key, view, hold_s, delay_s))  # type: ignore[arg-type]
                    total = done[-1].total_ms
                    progress(
                        f"{label}: press {i + 1}/{presses} {key} "
                        + (f"{total:.0f} ms" if total is not None else f"missed: {done[-1].missed}")
                    )
                figures = summarize(delay_s, view, done)  # type: ignore[arg-type]
                figures.path = "page"
                figures.frame_interval_ms = session.frame_interval_ms(started)
                runs.append(figures)
        finally:
            session.close()
    return runs
