"""``teleview study report``: seed 000's figures and tables from study results — the ratings per case with
their mode (Fig. 12), the completion times (Fig. 13), the tracking paths over the line (Fig. 14), the
normalised error (Table 3) — as PNG files and one Markdown and one HTML report that show them."""

from __future__ import annotations

import argparse
import html
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt

from teleview.common.cli import UsageError
from teleview.common.config import ConfigError
from teleview.common.study_tasks import TrackingTask
from teleview.study.protocol import load_protocol
from teleview.study.results import ResultsError, read_results
from teleview.study.tables import case_table, normalised_error_table

TASKS = ("tracking", "acquisition")


def _cases(runs: Sequence[dict[str, Any]]) -> list[tuple[float, bool]]:
    delays = sorted({float(r["delay_s"]) for r in runs})
    return [(d, True) for d in delays] + [(d, False) for d in delays]


def _label(case: tuple[float, bool]) -> str:
    return f"{case[0]:g} s\n{'PD' if case[1] else 'no PD'}"


def _per_case(
    runs: Sequence[dict[str, Any]], field: str, title: str, ylabel: str, out: Path, *, summary: str
) -> None:
    """One panel per task: each run's ``field`` per case (a dot per operator), the case's ``summary``
    (mode or mean) as a red triangle."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, task in zip(axes, TASKS, strict=True):
        mine = [r for r in runs if r["task"] == task]
        cases = _cases(mine)
        for i, case in enumerate(cases):
            values = [r[field] for r in mine if (float(r["delay_s"]), bool(r["prediction"])) == case]
            if not values:
                continue
            ax.scatter([i] * len(values), values, color="0.35", s=18)
            centre = statistics.mode(values) if summary == "mode" else statistics.mean(values)
            ax.scatter([i], [centre], marker="^", color="red", s=70, zorder=3)
        ax.set_xticks(range(len(cases)), [_label(c) for c in cases])
        ax.set_title(f"{task}")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _paths(runs: Sequence[dict[str, Any]], task: TrackingTask, out: Path) -> None:
    """The tracking paths at the longest delay, with and without prediction, over the line and its bands."""
    tracking = [r for r in runs if r["task"] == "tracking" and r.get("path")]
    longest = max((float(r["delay_s"]) for r in tracking), default=0.0)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    corners = task.corners()
    for ax, prediction in zip(axes, (True, False), strict=True):
        for offset, colour in ((task.adequate_m, "red"), (task.desired_m, "tab:blue")):
            for sign in (1, -1):
                ax.plot(corners[:, 0], corners[:, 1] + sign * offset, color=colour, lw=0.8)
        for r in tracking:
            if float(r["delay_s"]) == longest and bool(r["prediction"]) == prediction:
                path = list(zip(*r["path"], strict=True))
                ax.plot(path[1], path[2], lw=1.1, label=f"{r['operator']} ({r['time_s']:.0f} s)")
        ax.invert_yaxis()
        ax.set_ylabel("v, m (down)")
        ax.set_title(f"{longest:g} s delay, {'with' if prediction else 'without'} prediction")
        ax.legend(fontsize=7, loc="lower right")
    axes[-1].set_xlabel("u, m (right)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _markdown(runs: Sequence[dict[str, Any]], sources: Sequence[str]) -> str:
    return "\n".join(
        [
            "# teleview usability study: report",
            "",
            f"From {len(runs)} runs in {', '.join(sources)}.",
            "",
            "## Ratings per case (Fig. 12): dots per run, the red triangle the mode",
            "",
            "![ratings](fig12_ratings.png)",
            "",
            "## Completion times (Fig. 13): the red triangle the mean",
            "",
            "![times](fig13_times.png)",
            "",
            "## Tracking paths at the longest delay (Fig. 14)",
            "",
            "![paths](fig14_paths.png)",
            "",
            "## Normalised tracking error (Table 3): each operator's over its own at the shortest delay with "
            "prediction",
            "",
            normalised_error_table(runs),
            "",
            "## Tracking per case",
            "",
            case_table(runs, "tracking"),
            "",
            "## Acquisition per case",
            "",
            case_table(runs, "acquisition"),
            "",
        ]
    )


def _html(markdown: str) -> str:
    """The Markdown as a page: headings, images and tables (the report uses nothing else)."""
    body: list[str] = []
    table: list[str] = []
    for line in [*markdown.splitlines(), ""]:
        if line.startswith("|"):
            if not set(line) <= set("|-"):
                cells = [html.escape(c.strip()) for c in line.strip("|").split("|")]
                tag = "th" if not table else "td"
                table.append("<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in cells) + "</tr>")
            continue
        if table:
            body.append("<table>" + "".join(table) + "</table>")
            table = []
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('# '))}</h{level}>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](")
            body.append(f'<img alt="{html.escape(alt)}" src="{html.escape(src.rstrip(")"))}">')
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    style = (
        "body{font:15px system-ui,sans-serif;max-width:1100px;margin:2em auto;color:#222}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 8px}img{max-width:100%}"
    )
    head = f"<!doctype html><html lang=en><meta charset=utf-8><title>teleview study</title><style>{style}"
    return f"{head}</style><body>{''.join(body)}</body></html>\n"


def make_report(args: argparse.Namespace) -> int:
    runs: list[dict[str, Any]] = []
    try:
        for path in args.results:
            if not Path(path).is_file():
                raise UsageError(f"{path} does not exist")
            # A session's calibration cases train the rater; the figures are of the protocol's runs.
            runs += [r for r in read_results(Path(path)) if r.get("phase", "run") == "run"]
        task, _ = load_protocol(getattr(args, "protocol", None)).tasks()
    except (ResultsError, ConfigError) as exc:
        raise UsageError(str(exc)) from None
    if not runs:
        raise UsageError(f"no runs in {', '.join(args.results)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _per_case(
        runs,
        "rating",
        "Cooper-Harper ratings per case",
        "rating (1 best, 10 worst)",
        out / "fig12_ratings.png",
        summary="mode",
    )
    _per_case(runs, "time_s", "Completion times per case", "time, s", out / "fig13_times.png", summary="mean")
    _paths(runs, task, out / "fig14_paths.png")
    markdown = _markdown(runs, args.results)
    (out / "report.md").write_text(markdown)
    (out / "report.html").write_text(_html(markdown))
    print(f"study report: {out / 'report.html'} ({len(runs)} runs)")
    return 0
