"""``teleview bench motion-to-photon``: from a key press on the page to the page painting a view that shows
it, stage by stage, with the whole demo and a headless browser on this machine.

For each scripted press (left and right in turn, held briefly, the gimbal still before each), the times
along the way, all on this host's clock: the page handled the key (``Date.now()``), the operator published
the gimbal command (its ``sent_ns``, heard on an endpoint the operator listens on), the gimbal measured the
motion (the first attitude sample 0.3° off where it stood: its ``capture_ns``), the ground had the attitude
the first view showing the motion was made from (``attitude_arrival_ns``), that view was published
(``publish_ns``) and the page painted it or a newer one (its paint record's ``paintNs``). A view "shows"
the press when its yaw is 0.3° off the view's yaw before it (IMU noise of a still gimbal: 0.02-0.1°).
"""

from __future__ import annotations

import itertools
import math
import statistics
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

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
from teleview.demo.bench_motion_page import page_runs
from teleview.demo.bench_rig import DemoProcess, headless_page, pct, start_demo
from teleview.harness.processes import LOOPBACK, Probe, free_port

if TYPE_CHECKING:
    from playwright.sync_api import Page


def _yaw(q: Sequence[float]) -> float:
    return math.degrees(euler_from_quat(tuple(q))[0])  # type: ignore[arg-type]


def _off(yaw: float, ref: float) -> float:
    return abs((yaw - ref + 180.0) % 360.0 - 180.0)


class _Session:
    """One demo, its probe (onboard: attitude; ground: views; operator: commands) and the page."""

    def __init__(self, live: DemoProcess, operator_endpoint: str, page: Page, vehicle: str) -> None:
        self.page = page
        self.attitude = keys.gimbal_attitude(vehicle)
        self.cmd = keys.gimbal_cmd(vehicle)
        self.view_key = {v: keys.view(vehicle, v) for v in keys.VIEWS}
        self.probe = Probe([live.onboard_endpoint, live.ground_endpoint, operator_endpoint])
        for key in (self.attitude, self.cmd, self.view_key["composite"]):
            self.probe.watch(key)
        self._hold = threading.Event()  # never set: the key's hold time

    def close(self) -> None:
        self.probe.close()

    def show(self, view: View) -> None:
        """Make the page show ``view`` (P toggles), hearing that view on the probe as well."""
        if view == "delayed" and self.view_key["delayed"] not in self.probe.samples:
            self.probe.watch(self.view_key["delayed"])
        if self.page.evaluate("window.televiewStats.lastView") != view:
            self.page.keyboard.press("p")
            self.page.wait_for_function(f"window.televiewStats.lastView === '{view}'", timeout=10_000)
        self.probe.wait_count(self.view_key[view], 3, 10)

    # -- what the probe heard -------------------------------------------------------------------------
    def _attitudes(self, since: float) -> list[messages.AttitudeSample]:
        return [
            messages.decode(b, messages.AttitudeSample) for _, b, _ in self.probe.since(self.attitude, since)
        ]

    def _views(self, view: View, since: float, skip: int = 0) -> list[messages.CompositeHeader]:
        return [
            messages.decode(a or b"", messages.CompositeHeader)
            for _, _, a in self.probe.since(self.view_key[view], since)[skip:]
        ]

    def _still(self, view: View) -> tuple[float, float] | None:
        """(gimbal yaw, view yaw) once the view shows content from when the gimbal already stood still
        and it has stood still since (for the delayed view: the display delay and ``STILL_S`` later)."""
        now, now_ns = time.monotonic(), time.time_ns()
        views = self._views(view, now - 5.0)[-3:]  # the view's newest
        if not views:
            return None
        content_ns = min(h.display_ns if view == "composite" else h.ptz_capture_ns for h in views)
        start_ns = content_ns - int(STILL_S * 1e9)
        arrived = now - (now_ns - start_ns) / 1e9 - 0.1  # attitude reaches the probe within 0.1 s
        window = [a for a in self._attitudes(arrived) if a.capture_ns >= start_ns]
        if len(window) < 5 or window[0].capture_ns > start_ns + 50_000_000:  # not yet a full window
            return None
        yaws = [_yaw(a.q) for a in window]
        if max(yaws) - min(yaws) > STILL_DEG:
            return None
        return statistics.fmean(yaws), statistics.fmean(h.yaw_deg for h in views)

    def press(self, key: str, view: View, hold_s: float) -> PressTimes:
        out = PressTimes(key)
        refs: list[tuple[float, float]] = []
        looked = [0.0]

        def still() -> bool:  # looked at 50 times a second at most (samples come at ~130 Hz)
            if time.monotonic() - looked[0] < 0.02:
                return False
            looked[0] = time.monotonic()
            found = self._still(view)
            if found is not None:
                refs.append(found)
            return found is not None

        self.probe.wait_until(still, 15.0, "the gimbal and the view to stand still")
        gimbal_ref, view_ref = refs[-1]
        self.probe.forget(time.monotonic() - 5.0)  # what came before this press is not needed any more
        before = self.page.evaluate("window.televiewStats.lastKeyAtMs")
        pressed = time.monotonic()
        self.page.keyboard.down(key)
        self._hold.wait(hold_s)
        self.page.keyboard.up(key)
        key_ms = self.page.evaluate("window.televiewStats.lastKeyAtMs")
        if key_ms is None or key_ms == before:
            out.missed = "the page did not handle the key"
            return out
        out.key_ns = key_ns = int(key_ms * 1e6)
        deadline = time.monotonic() + SHOWN_WITHIN_S - (time.time_ns() - key_ns) / 1e9
        shown: list[messages.CompositeHeader] = []

        checked = [0]  # how many of the view's samples since the press were looked at

        def answered() -> bool:
            fresh = self._views(view, pressed, checked[0])
            checked[0] += len(fresh)
            for h in fresh:
                if h.publish_ns >= key_ns and _off(h.yaw_deg, view_ref) > MOVED_DEG:
                    shown.append(h)
                    return True
            return time.monotonic() >= deadline

        self.probe.wait_until(answered, SHOWN_WITHIN_S + 5.0, f"the {view} view (it stopped coming)")
        if not shown:
            out.missed = f"the {view} view did not show it within {SHOWN_WITHIN_S:g} s"
            return out
        out.points = self._points(
            shown[0], view, pressed=pressed, key_ns=key_ns, gimbal_ref=gimbal_ref, deadline=deadline
        )
        if out.points["paint"] is None:
            out.missed = f"the page did not paint the {view} view that showed it within {SHOWN_WITHIN_S:g} s"
        return out

    def _points(
        self,
        h: messages.CompositeHeader,
        view: View,
        *,
        pressed: float,
        key_ns: int,
        gimbal_ref: float,
        deadline: float,
    ) -> dict[str, int | None]:
        """When the press reached each stage: the command sent, the gimbal moving, its attitude, the
        composite that showed it, the page's paint of that composite."""
        return {
            "operator": next(
                (
                    c.sent_ns
                    for c in (
                        messages.decode(b, messages.GimbalCommand)
                        for _, b, _ in self.probe.since(self.cmd, pressed - 1.0)
                    )
                    if c.sent_ns >= key_ns
                ),
                None,
            ),
            "gimbal": next(
                (
                    a.capture_ns
                    for a in self._attitudes(pressed - 1.0)
                    if a.capture_ns >= key_ns and _off(_yaw(a.q), gimbal_ref) > MOVED_DEG
                ),
                None,
            ),
            "attitude": h.attitude_arrival_ns or None,
            "compose": h.publish_ns,
            "paint": self._painted(view, h.seq, deadline),
        }

    def _painted(self, view: View, seq: int, deadline: float) -> int | None:
        """When the page painted view ``seq`` or a newer one (it may skip to a newer), if by ``deadline``."""
        from playwright.sync_api import TimeoutError as PlaywrightTimeout  # noqa: PLC0415

        find = "([view, seq]) => window.televiewStats.paints.find(p => p.view === view && p.seq >= seq)"
        try:
            self.page.wait_for_function(
                find,
                arg=[view, seq],
                timeout=max(1.0, (deadline - time.monotonic()) * 1000),
                polling=20,
            )
        except PlaywrightTimeout:
            return None
        record = self.page.evaluate(find, [view, seq])
        return int(record["paintNs"])


def run_bench(
    *,
    delays_s: Sequence[float] = (0.0, 1.0),
    presses: int = 30,
    hold_s: float = 0.3,
    size: str = "960x540",
    rate_hz: float = 30.0,
    paths: Sequence[str] = ("server",),
    vehicle: str = "uav1",
    progress: Callable[[str], None] = lambda _line: None,
) -> list[RunFigures]:
    """For each delay a demo of its own: ``presses`` on the composite, and with a delay as many on the
    delayed view; one press before each set is not counted (it takes control, and warms up)."""
    runs: list[RunFigures] = []
    for delay_s in delays_s:
        operator_endpoint = f"tcp/{LOOPBACK}:{free_port()}"
        live = start_demo(
            delay_s=delay_s, size=size, rate_hz=rate_hz, extra_args=["--operator-listen", operator_endpoint]
        )
        try:
            progress(f"delay {delay_s:g} s: starting the demo")
            for up in (r"onboard \S+: up", r"ground \S+: up", r"operator \S+: up"):
                live.demo.wait_for(up, 180)
            if "page" in paths:  # the page first: nothing has made the ground compose yet
                width, height = (int(v) for v in size.split("x"))
                runs += page_runs(
                    live,
                    operator_endpoint,
                    delay_s=delay_s,
                    presses=presses,
                    hold_s=hold_s,
                    size=(width, height),
                    vehicle=vehicle,
                    progress=progress,
                )
            if "server" not in paths:
                continue
            with headless_page(live.demo.page_url()) as page:
                session = _Session(live, operator_endpoint, page, vehicle)
                try:
                    views: list[View] = ["composite", "delayed"] if delay_s > 0 else ["composite"]
                    for view in views:
                        session.show(view)
                        runs.append(
                            _run(
                                session,
                                delay_s=delay_s,
                                view=view,
                                presses=presses,
                                hold_s=hold_s,
                                progress=progress,
                            )
                        )
                finally:
                    session.close()
        finally:
            code = live.demo.stop(30)
            if code != 0:
                progress(f"the demo exited with {code}")
    return runs


def _run(
    session: _Session,
    *,
    delay_s: float,
    view: View,
    presses: int,
    hold_s: float,
    progress: Callable[[str], None],
) -> RunFigures:
    label = f"delay {delay_s:g} s, {view}"
    warm = session.press("ArrowRight", view, hold_s)
    progress(f"{label}: warm-up press {_describe(warm)}")
    done: list[PressTimes] = []
    started = time.time_ns()
    for i in range(presses):
        key = "ArrowLeft" if i % 2 == 0 else "ArrowRight"
        done.append(session.press(key, view, hold_s))
        progress(f"{label}: press {i + 1}/{presses} {key} {_describe(done[-1])}")
    figures = summarize(delay_s, view, done)
    times = sorted(
        p["paintNs"] / 1e6
        for p in session.page.evaluate("window.televiewStats.paints")
        if p["paintNs"] >= started and p["view"] == view
    )
    figures.frame_interval_ms = pct([b - a for a, b in itertools.pairwise(times)], 50)
    return figures


def _describe(p: PressTimes) -> str:
    if p.total_ms is None:
        return f"missed: {p.missed}"
    return f"{p.total_ms:.0f} ms (" + ", ".join(f"{s} {ms:.0f}" for s, ms in p.stages_ms().items()) + ")"
