"""``teleview eval servo``: seed 001's §6.3 simulations of the cascaded Smith predictor against the P
controller, printed as a table, plotted as PNG, and optionally written as JSON."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from teleview.cell.control import CascadeSmith, PController, tune
from teleview.cell.simulate import Response, figures, fopdt, simulate

T_D = 2.5
STEP_AT = 1.0
K_P = 0.18


@dataclass(frozen=True)
class ServoCase:
    """One simulation; ``group`` names the plot it belongs to."""

    group: str
    controller: str  # "smith" or "p"
    lam: float | None = None
    t_m: float = T_D
    disturbance_at: float | None = None
    k_c2: float | None = None
    duration: float = 30.0


def cases() -> list[ServoCase]:
    out = [ServoCase("step", "p")] + [ServoCase("step", "smith", lam) for lam in (0.2, 1.0, 2.0)]
    for at in (10.0, 3.0):
        out += [ServoCase(f"disturbance_{at:g}s", "p", disturbance_at=at, duration=60.0)]
        out += [
            ServoCase(f"disturbance_{at:g}s", "smith", lam, disturbance_at=at, duration=60.0)
            for lam in (0.2, 1.0, 2.0)
        ]
    out += [
        ServoCase("t_m_small_errors", "smith", 1.0, t_m=t_m) for t_m in (2.2, 2.3, 2.4, 2.5, 2.6, 2.7, 2.8)
    ]
    out += [ServoCase("t_m_large_errors", "smith", 1.0, t_m=t_m) for t_m in (1.5, 2.5, 3.5)]
    out += [
        ServoCase("k_c2", "smith", 1.0, disturbance_at=10.0, k_c2=k, duration=60.0) for k in (0.1, 0.2, 0.3)
    ]
    return out


def run_case(case: ServoCase, dt: float = 0.01) -> tuple[dict[str, Any], Response]:
    if case.controller == "p":
        controller: CascadeSmith | PController = PController(K_P)
    else:
        assert case.lam is not None
        controller = CascadeSmith(tune(case.lam, T_D, k_c2=case.k_c2), dt=dt, t_m=case.t_m)
    resp = simulate(controller, t_d=T_D, dt=dt, duration=case.duration, disturbance_at=case.disturbance_at)
    f = figures(resp, step_at=STEP_AT, disturbance_at=case.disturbance_at)
    peak = None
    if case.disturbance_at is not None:
        # The disturbance's own effect: against the same run without it (it may come during the rise).
        calm = simulate(controller, t_d=T_D, dt=dt, duration=case.duration)
        peak = float(np.max(np.abs(resp.y - calm.y)))
    # The gap to the target dynamics, before any disturbance (the P controller has no λ: measured
    # against the λ = 1 target for reference).
    lam = case.lam if case.lam is not None else 1.0
    before = resp.t < (case.disturbance_at if case.disturbance_at is not None else math.inf)
    gap = float(np.max(np.abs(resp.y - fopdt(resp.t, lam=lam, t_d=T_D, step_at=STEP_AT))[before]))
    row = {
        "group": case.group,
        "controller": case.controller,
        "lambda": case.lam,
        "t_d": T_D,
        "t_m": case.t_m if case.controller == "smith" else None,
        "k_c2": (case.k_c2 if case.k_c2 is not None else 1 / (2 * T_D))
        if case.controller == "smith"
        else None,
        "disturbance_at": case.disturbance_at,
        "settling_s": None if math.isnan(f.settling_s) else round(f.settling_s, 3),
        "overshoot_pct": round(f.overshoot_pct, 3),
        "iae": round(f.iae, 4),
        "disturbance_peak": None if peak is None else round(peak, 4),
        "steady_state_error": f.steady_state_error,
        "fopdt_max_error": round(gap, 5),
    }
    return row, resp


def plot(groups: dict[str, list[tuple[dict[str, Any], Response]]], out_dir: Path) -> list[Path]:
    import matplotlib  # noqa: PLC0415 - only this command plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for group, runs in groups.items():
        fig, ax = plt.subplots(figsize=(8, 4.5), dpi=100)
        ax.plot(runs[0][1].t, runs[0][1].r, "k--", lw=1, label="set-point")
        for row, resp in runs:
            label = "P, K_p = 0.18" if row["controller"] == "p" else f"Smith, λ = {row['lambda']:g}"
            if group.startswith("t_m"):
                label += f", t_m = {row['t_m']:g} s"
            if group == "k_c2":
                label += f", K_c2 = {row['k_c2']:g}"
            ax.plot(resp.t, resp.y, lw=1.4, label=label)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("output")
        ax.set_title(f"{group.replace('_', ' ')} (t_d = {T_D} s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        path = out_dir / f"servo_{group}.png"
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written


def evaluate(
    *, out_dir: Path | None, progress: Callable[[int, int], None] | None = None
) -> tuple[list[dict[str, Any]], list[Path]]:
    all_cases = cases()
    groups: dict[str, list[tuple[dict[str, Any], Response]]] = {}
    rows = []
    for i, case in enumerate(all_cases):
        row, resp = run_case(case)
        rows.append(row)
        groups.setdefault(case.group, []).append((row, resp))
        if progress is not None:
            progress(i + 1, len(all_cases))
    written = plot(groups, out_dir) if out_dir is not None else []
    return rows, written


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'group':18} {'ctrl':5} {'λ':>4} {'t_m':>4} {'Kc2':>4} {'dist':>4} | "
        f"{'settle s':>8} {'over %':>6} {'IAE':>7} {'d-peak':>6} {'ss err':>8} {'FOPDT':>6}"
    )
    lines = [head, "-" * len(head)]

    def f(v: Any, fmt: str) -> str:
        return (
            "-".rjust(int("".join(ch for ch in fmt.split(".", maxsplit=1)[0] if ch.isdigit()) or 1))
            if v is None
            else format(v, fmt)
        )

    for r in rows:
        lines.append(
            f"{r['group']:18} {r['controller']:5} {f(r['lambda'], '4g')} {f(r['t_m'], '4g')} "
            f"{f(r['k_c2'], '4g')} "
            f"{f(r['disturbance_at'], '4g')} | {f(r['settling_s'], '8.2f')} {r['overshoot_pct']:6.2f} "
            f"{r['iae']:7.3f} {f(r['disturbance_peak'], '6.3f')} {r['steady_state_error']:8.1e} "
            f"{r['fopdt_max_error'] * 100:5.1f}%"
        )
    return "\n".join(lines)


def write_json(rows: list[dict[str, Any]], path: Path) -> None:
    keys = [
        "controller",
        "lambda",
        "t_d",
        "t_m",
        "disturbance_at",
        "settling_s",
        "overshoot_pct",
        "iae",
        "disturbance_peak",
        "steady_state_error",
        "fopdt_max_error",
        "group",
        "k_c2",
    ]
    path.write_text(json.dumps({"runs": [{k: r[k] for k in keys} for r in rows]}, indent=1))
