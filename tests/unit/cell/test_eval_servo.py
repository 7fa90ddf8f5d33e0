"""``teleview eval servo`` prints its table, writes a plot per group and the JSON the issue describes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

KEYS = {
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
}


def test_eval_servo_writes_table_plots_and_json(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "teleview.common.cli",
            "eval",
            "servo",
            "--plots",
            str(tmp_path / "plots"),
            "--json",
            str(tmp_path / "servo.json"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    assert "settle s" in out and "smith" in out
    runs = json.loads((tmp_path / "servo.json").read_text())["runs"]
    assert all(set(r) >= KEYS for r in runs)
    assert {r["controller"] for r in runs} == {"smith", "p"}
    assert {r["lambda"] for r in runs if r["controller"] == "smith"} >= {0.2, 1.0, 2.0}
    assert {r["t_m"] for r in runs if r["t_m"] is not None} >= {1.5, 2.2, 2.5, 2.8, 3.5}
    assert {r["disturbance_at"] for r in runs} == {None, 3.0, 10.0}
    exact = next(r for r in runs if r["controller"] == "smith" and r["lambda"] == 1.0 and r["t_m"] == 2.5)
    assert exact["fopdt_max_error"] < 0.01
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert len(pngs) == 6 and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
