"""``teleview study simulate`` and ``report`` as a researcher runs them: simulated operators through part of
the protocol show the paper's pattern (prediction keeps error and time flat over the delays; without it
error grows with the delay), the report opens in a browser with its figures and tables, and a Ctrl-C in
the middle of a protocol keeps every finished run, which a rerun does not repeat."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from teleview.harness.browser import CHROMIUM, CHROMIUM_ARGS
from teleview.harness.processes import Process, run_teleview
from teleview.study.results import read_results


@pytest.fixture(scope="module")
def tracking(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("study")
    done = run_teleview(
        "study", "simulate", "--operators", "high-gain", "--tasks", "tracking", "--delays", "0.5", "1.5",
        "--results", str(out / "runs.jsonl"), "--json", str(out / "runs.json"), "--no-progress", timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    (out / "table.md").write_text(done.stdout)
    return out


def test_prediction_keeps_tracking_flat_and_its_absence_grows_the_error(tracking: Path) -> None:
    runs = json.loads((tracking / "runs.json").read_text())["runs"]
    fields = "operator task delay_s prediction error_area_px2 time_s desired_met adequate_met rating"
    assert len(runs) == 4 and set(runs[0]) == set(fields.split())
    by = {(r["delay_s"], r["prediction"]): r for r in runs}
    for key in ("error_area_px2", "time_s"):
        assert by[1.5, True][key] < 2 * by[0.5, True][key], key  # flat with prediction
    assert by[1.5, False]["error_area_px2"] >= 3 * by[1.5, True]["error_area_px2"]
    assert by[1.5, False]["error_area_px2"] > by[0.5, False]["error_area_px2"]
    assert by[1.5, False]["rating"] > by[1.5, True]["rating"]
    table = (tracking / "table.md").read_text()
    assert "| high-gain | 1.00 |" in table and "1.5 s no PD" in table


def test_the_report_opens_in_a_browser_with_its_figures_and_tables(tracking: Path) -> None:
    report = tracking / "report"
    done = run_teleview("study", "report", str(tracking / "runs.jsonl"), "--out", str(report))
    assert done.returncode == 0, done.stderr
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            page.goto((report / "report.html").as_uri())
            page.wait_for_function("Array.from(document.images).every((i) => i.complete)", timeout=30_000)
            widths = page.evaluate("Array.from(document.images).map((i) => i.naturalWidth)")
            assert len(widths) == 3 and all(w > 400 for w in widths), widths
            text = page.inner_text("body")
        finally:
            browser.close()
    assert "Normalised tracking error (Table 3)" in text and "high-gain" in text and "1.5 s no PD" in text


def test_a_ctrl_c_keeps_every_finished_run_and_a_rerun_does_not_repeat_them(tmp_path: Path) -> None:
    results = tmp_path / "runs.jsonl"
    args = ["study", "simulate", "--operators", "move-and-wait", "--tasks", "acquisition", "--delays", "0.5",
            "--results", str(results), "--no-progress"]  # fmt: skip
    first = Process(args)
    first.wait_for(r"study simulate: run 2/4 ", 300)
    assert first.stop(60) == 1, first.tail()
    kept = read_results(results)  # whole: every line a run
    assert 2 <= len(kept) < 4 and "stopped;" in first.tail()
    again = run_teleview(*args, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"{len(kept)} of 4 runs already in" in again.stderr
    assert read_results(results)[: len(kept)] == kept and len(read_results(results)) == 4
