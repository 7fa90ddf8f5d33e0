"""The two ways to the operator's eye, side by side in one demo run (``teleview bench demo --path``): the
page composing the view itself from the vehicle's H.264 (``page``) and the ground's JPEG composites
(``server``), each in the same headless Chromium (WebGL2 on SwiftShader; ``?compose=server`` for the
server path), at the same size. Each run: frames painted per second and the interval between them, the
content's age on screen, the bytes per second the page received and the ground received from the vehicle
for the streams it shows, the CPU of every process, and for the page path the browser's ceiling: a
pass-through shader drawing one uploaded texture at the same size, measured beside it."""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from teleview.common import keys, messages
from teleview.demo.bench_rig import DemoProcess, pct
from teleview.harness.browser import CHROMIUM, WEBGL_ARGS, normal_priority_for_children
from teleview.harness.processes import Probe, descendants

if TYPE_CHECKING:
    from playwright.sync_api import Page

PATHS = ("server", "page")
TICKS = os.sysconf("SC_CLK_TCK")
CEILING_MS = 5000
#: The PTZ picture's size, uploaded before each frame of the ceiling (as a decoded picture is).
PICTURE = (1920, 1080)


@dataclass
class PathRun:
    path: str
    size: str
    duration_s: float
    painted_per_s: float
    frame_interval_ms: dict[str, float]
    content_age_ms: dict[str, float]
    bytes_per_s: float  # what the page's socket brought, text and binary
    vehicle_bytes_per_s: float  # what the ground received from the vehicle, for the PTZ and omni streams
    cpu_percent: dict[str, float] = field(default_factory=dict)
    ceiling_per_s: float | None = None
    fallback: str | None = None  # why a page asked to compose did not


def cpu_ticks(pid: int) -> int:
    try:
        stat = open(f"/proc/{pid}/stat", encoding="ascii").read()  # noqa: SIM115 - one read
    except OSError:
        return 0
    fields = stat[stat.rindex(")") + 2 :].split()
    return int(fields[11]) + int(fields[12])


@dataclass
class ViewerCost:
    """The ground's CPU (%) with no page, and with ``pages`` pages composing the view themselves."""

    pages: int
    duration_s: float
    ground_cpu_none: float
    ground_cpu_pages: float
    operator_cpu_none: float
    operator_cpu_pages: float


@dataclass(frozen=True)
class _Bench:
    """What every path's run shares: the demo, the ground's health, the size, how long, how to tell."""

    live: DemoProcess
    probe: Probe
    health: str
    size: str
    duration_s: float
    cpu_by_role: Callable[[list[int]], dict[str, int]]
    progress: Callable[[str], None]


@contextmanager
def webgl_page(url: str, size: tuple[int, int]) -> Iterator[Page]:
    """The operator's page in Chromium with WebGL2 (SwiftShader), once it has painted a few frames."""
    from playwright.sync_api import sync_playwright  # noqa: PLC0415 - only the browser runs need it

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=WEBGL_ARGS)
        try:
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.goto(url)
            page.wait_for_function("window.televiewStats.framesPainted > 5", timeout=120_000)
            normal_priority_for_children("chromium")
            yield page
        finally:
            browser.close()


def measure_paths(
    live: DemoProcess,
    paths: Sequence[str],
    *,
    size: str,
    duration_s: float,
    cpu_by_role: Callable[[list[int]], dict[str, int]],
    vehicle: str = "uav1",
    progress: Callable[[str], None] = lambda _line: None,
) -> list[PathRun]:
    """Each of ``paths`` measured for ``duration_s`` in turn, on the running demo ``live``."""
    width, height = (int(v) for v in size.split("x"))
    url = live.demo.page_url()
    health = keys.health(vehicle, "ground")
    probe = Probe([live.ground_endpoint])  # the ground's health only: watching a view would make it compose
    probe.watch(health)
    try:
        bench = _Bench(live, probe, health, size, duration_s, cpu_by_role, progress)
        runs = []
        for path in paths:
            progress(f"path {path}: opening the page")
            with webgl_page(url if path == "page" else url + "&compose=server", (width, height)) as page:
                runs.append(_measure(page, path, bench))
        return runs
    finally:
        probe.close()


def _measure(page: Page, path: str, bench: _Bench) -> PathRun:
    live, probe, health, size = bench.live, bench.probe, bench.health, bench.size
    duration_s, cpu_by_role, progress = bench.duration_s, bench.cpu_by_role, bench.progress
    stats = page.evaluate("({path: televiewStats.path, reason: televiewStats.pathReason})")
    pids = [live.demo.proc.pid, *descendants(live.demo.proc.pid)]
    pids += [p for p in descendants(os.getpid()) if p not in pids]
    cpu0, t0, wall0 = cpu_by_role(pids), time.monotonic(), time.time_ns()
    painted0, bytes0 = page.evaluate("[televiewStats.framesPainted, televiewStats.bytesReceived]")
    tick = threading.Event()  # never set: the measurement's clock, with a progress line every 5 s
    while (left := t0 + duration_s - time.monotonic()) > 0:
        tick.wait(min(5.0, left))
        progress(f"path {path}: {time.monotonic() - t0:.0f}/{duration_s:.0f} s")
    elapsed = time.monotonic() - t0
    cpu1 = cpu_by_role(pids)
    painted1, bytes1 = page.evaluate("[televiewStats.framesPainted, televiewStats.bytesReceived]")
    paints = [p for p in page.evaluate("televiewStats.paints") if p["paintNs"] >= wall0]
    times = sorted(p["paintNs"] / 1e6 for p in paints)
    intervals = [b - a for a, b in itertools.pairwise(times)]
    reports = [messages.decode(p, messages.Health) for _, p, _ in probe.since(health, t0)]
    vehicle = [
        sum(float(r.cameras.get(c, {}).get("bytes_per_s", 0.0)) for c in ("ptz", "omni")) for r in reports
    ]
    ceiling = None
    if stats["path"] == "page":
        progress(f"path {path}: the ceiling, a pass-through shader at the same size")
        ceiling = round(
            float(page.evaluate(f"televiewPagePath.ceiling({PICTURE[0]}, {PICTURE[1]}, {CEILING_MS})")), 1
        )
    return PathRun(
        path=stats["path"],
        size=size,
        duration_s=round(elapsed, 1),
        painted_per_s=round((painted1 - painted0) / elapsed, 1),
        frame_interval_ms={"p50": pct(intervals, 50), "p95": pct(intervals, 95)},
        content_age_ms={
            "p50": pct([p["ageMs"] for p in paints], 50),
            "p95": pct([p["ageMs"] for p in paints], 95),
        },
        bytes_per_s=round((bytes1 - bytes0) / elapsed),
        vehicle_bytes_per_s=round(sum(vehicle) / len(vehicle)) if vehicle else 0.0,
        cpu_percent={
            role: round(100 * (cpu1.get(role, 0) - ticks) / TICKS / elapsed, 1)
            for role, ticks in sorted(cpu0.items())
        },
        ceiling_per_s=ceiling,
        fallback=stats["reason"] if path == "page" and stats["path"] != "page" else None,
    )


def viewer_cost(
    live: DemoProcess,
    *,
    pages: int,
    size: str,
    duration_s: float,
    cpu_by_role: Callable[[list[int]], dict[str, int]],
    progress: Callable[[str], None] = lambda _line: None,
) -> ViewerCost:
    """The ground's and the operator's CPU over ``duration_s`` with no page open, then with ``pages``
    composing pages in one browser: what the viewers cost them."""
    from playwright.sync_api import sync_playwright  # noqa: PLC0415 - only the browser runs need it

    width, height = (int(v) for v in size.split("x"))
    pids = [live.demo.proc.pid, *descendants(live.demo.proc.pid)]

    def cpu() -> dict[str, float]:
        before, t0 = cpu_by_role(pids), time.monotonic()
        threading.Event().wait(duration_s)  # never set: the measurement's clock
        after, elapsed = cpu_by_role(pids), time.monotonic() - t0
        return {role: 100 * (after.get(role, 0) - n) / TICKS / elapsed for role, n in before.items()}

    progress("viewers: the ground with no page")
    none = cpu()
    url = live.demo.page_url("viewer")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=WEBGL_ARGS)
        try:
            tabs = [browser.new_page(viewport={"width": width, "height": height}) for _ in range(pages)]
            for tab in tabs:
                tab.goto(url)
            for tab in tabs:
                tab.wait_for_function("window.televiewStats.framesPainted > 3", timeout=180_000)
                if tab.evaluate("window.televiewStats.path") != "page":
                    raise RuntimeError(
                        f"a viewer's page does not compose: {tab.evaluate('televiewStats.pathReason')}"
                    )
            normal_priority_for_children("chromium")
            progress(f"viewers: the ground with {pages} composing pages")
            many = cpu()
        finally:
            browser.close()
    return ViewerCost(
        pages=pages,
        duration_s=duration_s,
        ground_cpu_none=round(none.get("ground", 0.0), 1),
        ground_cpu_pages=round(many.get("ground", 0.0), 1),
        operator_cpu_none=round(none.get("operator", 0.0), 1),
        operator_cpu_pages=round(many.get("operator", 0.0), 1),
    )


def format_runs(runs: Sequence[PathRun]) -> str:
    lines = [
        f"{'path':<7} {'painted/s':>9} {'interval p50/p95 ms':>20} {'age p50/p95 ms':>15} "
        f"{'page kB/s':>9} {'vehicle kB/s':>12} {'ceiling/s':>9}  cpu %"
    ]
    for r in runs:
        cpu = "  ".join(f"{k} {v}" for k, v in r.cpu_percent.items() if v >= 1.0)
        ceiling = "" if r.ceiling_per_s is None else f"{r.ceiling_per_s:.1f}"
        interval = f"{r.frame_interval_ms['p50']:.1f}/{r.frame_interval_ms['p95']:.1f}"
        age = f"{r.content_age_ms['p50']:.0f}/{r.content_age_ms['p95']:.0f}"
        lines.append(
            f"{r.path:<7} {r.painted_per_s:>9.1f} {interval:>20} {age:>15} {r.bytes_per_s / 1e3:>9.0f}"
            f" {r.vehicle_bytes_per_s / 1e3:>12.0f} {ceiling:>9}  {cpu}"
            + (f"  (asked for page: {r.fallback})" if r.fallback else "")
        )
    return "\n".join(lines)
