"""What ``teleview bench motion-to-photon`` measures a press by, on either path: the stages, the figures of
a run, their summary and their table."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from teleview.demo.bench_rig import pct

View = Literal["composite", "delayed"]
#: The stages of a press, each ending at the point it is named after: ``operator`` (the page's key event
#: until the operator server published the command: page, WebSocket, server), ``gimbal`` (until the gimbal
#: measured 0.3° of motion: Zenoh to the onboard service, MAVLink, actuator lag), ``attitude`` (until the
#: ground had the attitude the first view showing the motion was made from), ``compose`` (until that view
#: was published; for the delayed view this holds the display delay), ``paint`` (until the page painted it).
STAGES = ("operator", "gimbal", "attitude", "compose", "paint")
MOVED_DEG = 0.3
STILL_DEG = 0.15  # the gimbal's spread over the still window (IMU noise: 0.02-0.1°)
STILL_S = 0.4
SHOWN_WITHIN_S = 3.0


@dataclass
class PressTimes:
    """One press: its wall-clock points (ns), or why it was missed."""

    key: str
    key_ns: int = 0
    points: dict[str, int | None] = field(default_factory=dict)  # stage -> when it ended
    missed: str | None = None

    @property
    def total_ms(self) -> float | None:
        painted = self.points.get("paint")
        return None if self.missed or painted is None else (painted - self.key_ns) / 1e6

    def stages_ms(self) -> dict[str, float]:
        """Each stage's length; a stage whose end is unknown is left out (and the next one spans both)."""
        out, last = {}, self.key_ns
        for stage in STAGES:
            end = self.points.get(stage)
            if end is not None:
                out[stage] = (end - last) / 1e6
                last = end
        return out


@dataclass
class RunFigures:
    delay_s: float
    view: View
    presses: int
    missed: int
    p50_ms: float
    p95_ms: float
    max_ms: float
    stages: dict[str, float]  # p50 of each stage's length
    stages_p95: dict[str, float]
    press_ms: list[float]
    press_stages_ms: list[dict[str, float]]
    misses: list[str]
    #: Who composed what the page showed: the ground (``server``) or the page itself (``page``).
    path: str = "server"
    #: The page's median interval between frames over the same presses.
    frame_interval_ms: float | None = None

    def as_json(self) -> dict[str, object]:
        """The figures for ``--json``; a figure with no presses behind it is null (not NaN)."""

        def clean(v: float) -> float | None:
            return None if math.isnan(v) else v

        return {
            "path": self.path,
            "frame_interval_ms": None if self.frame_interval_ms is None else clean(self.frame_interval_ms),
            "delay_s": self.delay_s,
            "view": self.view,
            "presses": self.presses,
            "missed": self.missed,
            "p50_ms": clean(self.p50_ms),
            "p95_ms": clean(self.p95_ms),
            "max_ms": clean(self.max_ms),
            "stages": {s: clean(v) for s, v in self.stages.items()},
            "stages_p95": {s: clean(v) for s, v in self.stages_p95.items()},
            "press_ms": self.press_ms,
            "press_stages_ms": self.press_stages_ms,
            "misses": self.misses,
        }


def summarize(delay_s: float, view: View, presses: Sequence[PressTimes]) -> RunFigures:
    done = [p for p in presses if p.total_ms is not None]
    totals = [p.total_ms for p in done if p.total_ms is not None]
    rows = [p.stages_ms() for p in done]
    return RunFigures(
        delay_s=delay_s,
        view=view,
        presses=len(done),
        missed=len(presses) - len(done),
        p50_ms=pct(totals, 50),
        p95_ms=pct(totals, 95),
        max_ms=round(max(totals), 1) if totals else float("nan"),
        stages={s: pct([r[s] for r in rows if s in r], 50) for s in STAGES},
        stages_p95={s: pct([r[s] for r in rows if s in r], 95) for s in STAGES},
        press_ms=[round(t, 1) for t in totals],
        press_stages_ms=[{s: round(ms, 1) for s, ms in r.items()} for r in rows],
        misses=[f"{p.key}: {p.missed}" for p in presses if p.missed],
    )


def format_runs(runs: Sequence[RunFigures]) -> str:
    lines = []
    for r in runs:
        per_frame = ""
        if r.frame_interval_ms and not math.isnan(r.frame_interval_ms):
            per_frame = (
                f"  frame interval {r.frame_interval_ms} ms (p50 {r.p50_ms / r.frame_interval_ms:.2f}x, "
                f"p95 {r.p95_ms / r.frame_interval_ms:.2f}x)"
            )
        lines.append(
            f"{r.path:<6} delay {r.delay_s:g} s {r.view:<9} presses {r.presses} (missed {r.missed})  key to "
            f"painted: p50 {r.p50_ms} ms  p95 {r.p95_ms} ms  max {r.max_ms} ms" + per_frame
        )
        lines.append("    stages p50: " + "  ".join(f"{s} {v}" for s, v in r.stages.items()))
        lines.append("    stages p95: " + "  ".join(f"{s} {v}" for s, v in r.stages_p95.items()))
        lines.extend(f"    missed: {m}" for m in r.misses)
    return "\n".join(lines)
