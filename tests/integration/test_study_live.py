"""``teleview study simulate --live``: a simulated operator through the real onboard and ground services in
real time agrees with the same runs in-process on a simulated clock (within 25 % in error and time, the
issue's bound), and a service that dies in the middle of a protocol ends it with the service named and
every finished run kept."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from teleview.harness.processes import Process, run_teleview
from teleview.study.results import read_results

#: The issue's bound on the live runs' disagreement with the in-process ones.
AGREE = 0.25


def _simulate(out: Path, operator: str, *args: str) -> dict[tuple[float, bool], dict[str, object]]:
    out.mkdir()
    done = run_teleview(
        "study", "simulate", "--operators", operator, "--tasks", "tracking", *args,
        "--results", str(out / "runs.jsonl"), "--json", str(out / "runs.json"), "--no-progress", timeout=900,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return {(r["delay_s"], r["prediction"]): r for r in json.loads((out / "runs.json").read_text())["runs"]}


def _agree(
    live: dict[tuple[float, bool], dict[str, object]], sim: dict[tuple[float, bool], dict[str, object]]
) -> None:
    assert live.keys() == sim.keys()
    for case, run in live.items():
        for field in ("error_area_px2", "time_s"):
            got, want = float(run[field]), float(sim[case][field])  # type: ignore[arg-type]
            assert abs(got - want) <= AGREE * want, f"{case} {field}: live {got:.1f}, in-process {want:.1f}"


def test_a_live_run_agrees_with_the_in_process_one(tmp_path: Path) -> None:
    """The quickest model's quickest case (the slow test below has every case of the issue's model)."""
    case = ("high-gain", "--delays", "1.5", "--prediction", "on")
    _agree(_simulate(tmp_path / "live", *case, "--live"), _simulate(tmp_path / "sim", *case))


@pytest.mark.slow
def test_a_live_run_per_condition_agrees_with_the_in_process_one(tmp_path: Path) -> None:
    """The issue's item: the crossover model's six tracking cases (about four minutes)."""
    _agree(_simulate(tmp_path / "live", "crossover", "--live"), _simulate(tmp_path / "sim", "crossover"))


def _children(pid: int) -> dict[int, str]:
    """The processes ``pid`` started: pid -> command line."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
        if ppid == pid:
            found[int(entry.name)] = cmdline
    return found


def test_a_live_service_that_dies_ends_the_protocol_naming_it_and_keeping_finished_runs(
    tmp_path: Path,
) -> None:
    results = tmp_path / "runs.jsonl"
    study = Process([
        "study", "simulate", "--live", "--operators", "high-gain", "--tasks", "acquisition",
        "--delays", "0.5", "--results", str(results), "--no-progress",
    ])  # fmt: skip
    try:
        study.wait_for("run 1/4", timeout=240)
        services = _children(study.proc.pid)
        (ground,) = (pid for pid, cmd in services.items() if " ground " in cmd)
        (onboard,) = (pid for pid, cmd in services.items() if " onboard " in cmd)
        os.kill(ground, signal.SIGKILL)
        assert study.wait(60) == 1
    finally:
        study.stop(10)
    assert "the live ground service exited (-9)" in study.tail(50)
    kept = read_results(results)
    assert 1 <= len(kept) < 4 and all(r["task"] == "acquisition" for r in kept)
    assert not Path(f"/proc/{onboard}").exists(), "the onboard service outlived the study"


def test_a_protocol_whose_tasks_the_simulated_scene_does_not_show_is_refused_before_anything_starts(
    tmp_path: Path,
) -> None:
    default = Path(__file__).parents[2] / "study/src/teleview/study/protocol.yaml"
    protocol = tmp_path / "wide.yaml"
    protocol.write_text(default.read_text().replace("half_length_m: 1.1", "half_length_m: 1.4"))
    done = run_teleview(
        "study", "simulate", "--live", "--protocol", str(protocol), "--results", str(tmp_path / "r.jsonl"),
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert "--live: the simulated scene shows the default protocol's tasks" in done.stderr
    assert not (tmp_path / "r.jsonl").exists()
