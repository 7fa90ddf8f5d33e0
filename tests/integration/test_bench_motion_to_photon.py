"""``teleview bench motion-to-photon`` as a user runs it, briefly: the demo, headless Chromium, three key
presses on each view with a 1 s display delay, on a page that composes the view itself and on the
ground's composites. What is held is the mechanism (every press measured, stage by stage on the server
path, against the page's own frame interval on the page path, the JSON's shape); how fast is the
machine's figure, printed, not asserted. The delayed view cannot show a press before the display delay
has passed: that is held on both paths."""

from __future__ import annotations

import json
from pathlib import Path

from teleview.demo.bench_motion_figures import STAGES
from teleview.harness.processes import run_teleview

PRESSES = 3


def test_bench_motion_to_photon_measures_each_press_by_stage(tmp_path: Path) -> None:
    path = tmp_path / "m2p.json"
    out = run_teleview(
        "bench",
        "motion-to-photon",
        "--presses",
        str(PRESSES),
        "--delay",
        "1.0",
        "--size",
        "640x360",
        "--path",
        "both",
        "--json",
        str(path),
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    print(out.stdout)
    assert "bench motion-to-photon: delay 1 s, composite: press 1/3" in out.stderr  # progress lines
    runs = json.loads(path.read_text())["runs"]
    assert [(r["path"], r["delay_s"], r["view"]) for r in runs] == [
        ("page", 1.0, "composite"),
        ("page", 1.0, "delayed"),
        ("server", 1.0, "composite"),
        ("server", 1.0, "delayed"),
    ]
    for run in runs:
        assert {
            "delay_s",
            "view",
            "presses",
            "p50_ms",
            "p95_ms",
            "max_ms",
            "stages",
            "frame_interval_ms",
        } <= run.keys()
        # A press may miss on a machine that stalls for seconds; most are measured, and each stage of them.
        assert run["presses"] + run["missed"] == PRESSES and run["presses"] >= PRESSES - 1, run
        assert 0 < run["p50_ms"] <= run["p95_ms"] <= run["max_ms"] < 4000, run
        assert run["frame_interval_ms"] > 0, run
        assert len(run["press_ms"]) == len(run["press_stages_ms"]) == run["presses"]
        for total, stages in zip(run["press_ms"], run["press_stages_ms"], strict=True):
            assert abs(sum(stages.values()) - total) < 1.0, (total, stages)  # the stages add up
    for run in runs[2:]:  # the server path: every stage seen
        assert set(run["stages"]) == set(STAGES), run["stages"]
        assert all(v is not None for v in run["stages"].values()), run["stages"]
    for run in runs[:2]:  # the page path: the command's way out, and the page's frame
        assert all("paint" in s and set(s) <= {"operator", "paint"} for s in run["press_stages_ms"]), run
    for delayed in (runs[1], runs[3]):
        assert min(delayed["press_ms"]) >= 1000, delayed["press_ms"]
