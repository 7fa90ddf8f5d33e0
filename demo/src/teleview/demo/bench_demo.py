"""``teleview bench demo``: the demo's processes as a user runs them, and where the content's age goes.

Starts ``teleview demo`` (real processes on loopback), opens the page in headless Chromium, and measures
for a while: the age of the PTZ content in each composite when published (p50/p95) and its split by stage
(``messages.STAGES``), composites per second, frames painted per second in the page and their age on
screen, and the CPU each process took. Also how long after the start the first composite and the first
one with omni fill came.
"""

from __future__ import annotations

import os
import statistics
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from teleview.common import keys, messages
from teleview.demo.bench_paths import PathRun, ViewerCost, format_runs, measure_paths, viewer_cost
from teleview.demo.bench_rig import headless_page, pct, start_demo
from teleview.harness.processes import Probe, Process, descendants

TICKS = os.sysconf("SC_CLK_TCK")


@dataclass
class DemoFigures:
    delay_s: float
    rate_hz: float
    duration_s: float
    first_composite_s: float
    first_omni_s: float
    composites_per_s: float
    content_age_p50_ms: float
    content_age_p95_ms: float
    stages_p50_ms: dict[str, float]
    stages_p95_ms: dict[str, float]
    render_hz_p50: float
    painted_per_s: float | None
    paint_age_p50_ms: float | None
    paint_age_p95_ms: float | None
    relay_p50_ms: float | None
    page_p50_ms: float | None
    cpu_percent: dict[str, float] = field(default_factory=dict)
    #: Each path to the eye measured after these, side by side (:mod:`teleview.demo.bench_paths`).
    runs: list[PathRun] = field(default_factory=list)
    #: The ground's CPU with no page and with some composing pages (``--viewers``).
    viewers: ViewerCost | None = None


def _cpu_ticks(pid: int) -> int:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return 0
    fields = stat[stat.rindex(")") + 2 :].split()
    return int(fields[11]) + int(fields[12])


def _role(pid: int) -> str:
    """The teleview subcommand a process runs (``onboard``, ``stereo source``), or its command name."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        comm = Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return str(pid)
    args = [a.decode() for a in argv if a]
    if "teleview.common.cli" in args:
        rest = args[args.index("teleview.common.cli") + 1 :]
        return " ".join(a for a in rest[:2] if not a.startswith("-") and "/" not in a)[:24] or "teleview"
    return comm


def _cpu_by_role(pids: list[int]) -> dict[str, int]:
    out: dict[str, int] = {}
    for pid in pids:
        role = _role(pid)
        out[role] = out.get(role, 0) + _cpu_ticks(pid)
    return out


@dataclass
class _DemoRun:
    probe: Probe
    key: str
    demo: Process
    duration_s: float
    delay_s: float
    rate_hz: float
    progress: Callable[[str], None]
    first_s: float = 0.0
    first_omni_s: float = 0.0


def run_bench(
    *,
    duration_s: float,
    delay_s: float = 0.0,
    size: str = "960x540",
    rate_hz: float = 30.0,
    browser: bool = True,
    paths: Sequence[str] = (),
    viewers: int = 0,
    vehicle: str = "uav1",
    progress: Callable[[str], None] = lambda _line: None,
) -> DemoFigures:
    started = time.monotonic()
    live = start_demo(delay_s=delay_s, size=size, rate_hz=rate_hz)
    demo = live.demo
    probe = Probe([live.ground_endpoint])
    run = _DemoRun(probe, keys.view(vehicle), demo, duration_s, delay_s, rate_hz, progress)
    probe.watch(run.key)
    try:
        progress("waiting for the first composites")
        run.first_s = probe.wait_until(lambda: probe.count(run.key) > 0, 120, "a composite") - started
        run.first_omni_s = (
            probe.wait_until(lambda: _has_omni(probe, run.key), 120, "a composite with omni fill") - started
        )
        progress(f"first composite after {run.first_s:.1f} s, with omni fill after {run.first_omni_s:.1f} s")
        figures = _measure_with_page(run, demo.page_url()) if browser else _measure(run, None)
        probe.close()  # no more composites wanted: the page path's run must not make the ground compose
        figures.runs = measure_paths(
            live, paths, size=size, duration_s=duration_s, cpu_by_role=_cpu_by_role, progress=progress
        )
        if viewers:
            figures.viewers = viewer_cost(
                live,
                pages=viewers,
                size=size,
                duration_s=duration_s,
                cpu_by_role=_cpu_by_role,
                progress=progress,
            )
        return figures
    finally:
        probe.close()
        code = demo.stop(30)
        if code != 0:
            progress(f"the demo exited with {code}")


def _has_omni(probe: Probe, key: str) -> bool:
    samples = probe.samples[key]  # called with the probe's lock held (wait_until)
    if not samples:
        return False
    h = messages.decode(samples[-1][2] or b"", messages.CompositeHeader)
    return h.omni_capture_ns is not None and h.omni_fraction > 0


def _measure_with_page(run: _DemoRun, url: str) -> DemoFigures:
    with headless_page(url) as page:
        return _measure(run, page)


def _measure(run: _DemoRun, page: Any) -> DemoFigures:
    pids = [run.demo.proc.pid, *descendants(run.demo.proc.pid)]
    pids += [p for p in descendants(os.getpid()) if p not in pids]  # the browser, when there is one
    cpu0 = _cpu_by_role(pids)
    painted0 = page.evaluate("window.televiewStats.framesPainted") if page is not None else 0
    t0 = time.monotonic()
    deadline = t0 + run.duration_s
    tick = threading.Event()  # never set: the measurement's clock, with a progress line every 5 s
    while (left := deadline - time.monotonic()) > 0:
        tick.wait(min(5.0, left))
        done = time.monotonic() - t0
        run.progress(f"measuring: {done:.0f}/{run.duration_s:.0f} s, {run.probe.count(run.key)} composites")
    elapsed = time.monotonic() - t0
    cpu1 = _cpu_by_role(pids)
    samples = run.probe.since(run.key, t0)
    headers = [messages.decode(a or b"", messages.CompositeHeader) for _, _, a in samples]
    ages = [(h.publish_ns - h.ptz_capture_ns) / 1e6 for h in headers]
    rows = [h.ptz_stages_ms for h in headers if h.ptz_stages_ms]
    painted = paint50 = paint95 = relay = page_ms = None
    if page is not None:
        painted = round((page.evaluate("window.televiewStats.framesPainted") - painted0) / elapsed, 1)
        paints = [p for p in page.evaluate("window.televiewStats.paints") if p["view"] == "composite"]
        paint50 = pct([p["ageMs"] for p in paints], 50)
        paint95 = pct([p["ageMs"] for p in paints], 95)
        relay = pct([p["relayMs"] for p in paints], 50)
        page_ms = pct([p["pageMs"] for p in paints], 50)
    return DemoFigures(
        delay_s=run.delay_s,
        rate_hz=run.rate_hz,
        duration_s=round(elapsed, 1),
        first_composite_s=round(run.first_s, 2),
        first_omni_s=round(run.first_omni_s, 2),
        composites_per_s=round(len(headers) / elapsed, 1),
        content_age_p50_ms=pct(ages, 50),
        content_age_p95_ms=pct(ages, 95),
        stages_p50_ms={s: pct([r.get(s, 0.0) for r in rows], 50) for s in messages.STAGES},
        stages_p95_ms={s: pct([r.get(s, 0.0) for r in rows], 95) for s in messages.STAGES},
        render_hz_p50=round(statistics.median([h.render_hz for h in headers]), 1) if headers else 0.0,
        painted_per_s=painted,
        paint_age_p50_ms=paint50,
        paint_age_p95_ms=paint95,
        relay_p50_ms=relay,
        page_p50_ms=page_ms,
        cpu_percent={
            role: round(100 * (cpu1.get(role, 0) - ticks) / TICKS / elapsed, 1)
            for role, ticks in sorted(cpu0.items())
        },
    )


def format_figures(figures: DemoFigures) -> str:
    lines = []
    for name, value in asdict(figures).items():
        if name in ("runs", "viewers"):
            continue
        if isinstance(value, dict):
            lines.append(f"{name:<22} " + "  ".join(f"{k} {v}" for k, v in value.items()))
        else:
            lines.append(f"{name:<22} {value}")
    if figures.runs:
        lines += ["", "side by side, in one Chromium (WebGL2 on SwiftShader):", format_runs(figures.runs)]
    if (v := figures.viewers) is not None:
        lines.append(
            f"viewers: ground CPU {v.ground_cpu_none} % with no page, {v.ground_cpu_pages} % with {v.pages} "
            f"composing pages; operator {v.operator_cpu_none} % and {v.operator_cpu_pages} %"
        )
    return "\n".join(lines)
