"""The study's tables from its runs: Table 3 of seed 000 (each operator's tracking error divided by its
own at the shortest delay with prediction), and the mean time and modal rating per case."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any


def _cases(runs: Sequence[dict[str, Any]]) -> list[tuple[float, bool]]:
    """The cases in seed 000's column order: each delay with prediction, then each without."""
    delays = sorted({float(r["delay_s"]) for r in runs})
    return [(d, True) for d in delays] + [(d, False) for d in delays]


def _label(delay: float, prediction: bool) -> str:
    return f"{delay:g} s {'PD' if prediction else 'no PD'}"


def normalised_error_table(runs: Sequence[dict[str, Any]]) -> str:
    """Table 3 as Markdown: tracking error over the operator's own at the shortest delay with prediction
    ("-" where a run did not finish or lost control)."""
    tracking = [r for r in runs if r["task"] == "tracking"]
    if not tracking:
        return "(no tracking runs)"
    cases = _cases(tracking)
    head = "| operator | " + " | ".join(_label(*c) for c in cases) + " |"
    lines = [head, "|" + "---|" * (len(cases) + 1)]
    for name in sorted({r["operator"] for r in tracking}):
        mine = {(float(r["delay_s"]), bool(r["prediction"])): r for r in tracking if r["operator"] == name}
        base = mine.get(cases[0])
        cells = []
        for case in cases:
            r = mine.get(case)
            ok = r is not None and base is not None and r["completed"] and base["error_area_m2"]
            cells.append(f"{r['error_area_m2'] / base['error_area_m2']:.2f}" if ok else "-")  # type: ignore[index]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def case_table(runs: Sequence[dict[str, Any]], task: str) -> str:
    """Per case: the mean time, the mean error (tracking) and the modal Cooper-Harper rating, Markdown."""
    mine = [r for r in runs if r["task"] == task]
    lines = [
        "| case | runs | mean time s | mean error m² | modal rating | desired met | adequate met |",
        "|---|---|---|---|---|---|---|",
    ]
    for case in _cases(mine):
        rs = [r for r in mine if (float(r["delay_s"]), bool(r["prediction"])) == case]
        errors = [r["error_area_m2"] for r in rs if r["error_area_m2"] is not None]
        error = f"{statistics.mean(errors):.4f}" if errors else "-"
        lines.append(
            f"| {_label(*case)} | {len(rs)} | {statistics.mean(r['time_s'] for r in rs):.1f} | {error} | "
            f"{statistics.mode(r['rating'] for r in rs)} | {sum(r['desired_met'] for r in rs)}/{len(rs)} | "
            f"{sum(r['adequate_met'] for r in rs)}/{len(rs)} |"
        )
    return "\n".join(lines)
