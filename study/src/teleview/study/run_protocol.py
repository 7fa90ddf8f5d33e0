"""``teleview study simulate``: every simulated operator through the protocol's runs, each run's result
kept in the results file as soon as it is done (a rerun skips what is there), the scores printed as the
paper's Table 3 (each operator's error over its own at the shortest delay with prediction)."""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import zlib
from collections.abc import Generator
from pathlib import Path
from typing import Any

from tqdm import tqdm

from teleview.common.cli import UsageError, wait_for_signal
from teleview.common.config import ConfigError
from teleview.common.rig import RigConfig
from teleview.common.study_tasks import AcquisitionTask, TrackingTask, acquisition_picture, tracking_picture
from teleview.study.live import LiveError, live_run, live_services
from teleview.study.protocol import Protocol, load_protocol
from teleview.study.results import ResultsError, read_results, run_key, write_json, write_results
from teleview.study.scoring import RunResult
from teleview.study.simulate import Condition, Scene, run
from teleview.study.tables import normalised_error_table

JSON_FIELDS = (
    "operator",
    "task",
    "delay_s",
    "prediction",
    "error_area_px2",
    "time_s",
    "desired_met",
    "adequate_met",
    "rating",
)


def _scenes(protocol: Protocol) -> dict[str, Scene]:
    """The two tasks' scenes in the protocol's sizes (the simulator, imported only when simulating)."""
    from teleview.sim.scenes import TASK_MPP, picture_world  # noqa: PLC0415

    tracking, acquisition = protocol.tasks()
    settings, rig = protocol.settings(), RigConfig()
    pictures = {
        "tracking": tracking_picture(tracking, TASK_MPP["tracking"]),
        "acquisition": acquisition_picture(acquisition, TASK_MPP["acquisition"]),
    }
    return {
        task: Scene(
            picture_world(picture, metres_per_px=TASK_MPP[task], distance_m=settings.distance_m),
            rig,
            settings,
        )
        for task, picture in pictures.items()
    }


Runs = Generator[tuple[str, Condition, RunResult | None], None, None]


def _seed(protocol: Protocol, name: str, condition: Condition) -> int:
    """The same run, the same noise."""
    return zlib.crc32(repr((protocol.seed, name, _key(condition))).encode())


def _in_process_runs(protocol: Protocol, todo: list[tuple[str, Condition]]) -> Runs:
    scenes = _scenes(protocol) if todo else {}
    tracking, acquisition = protocol.tasks()
    models = {m.name: m for m in protocol.models()}
    for name, condition in todo:
        result = run(
            scenes[condition.task],
            condition,
            models[name],
            tracking=tracking,
            acquisition=acquisition,
            seed=_seed(protocol, name, condition),
        )
        yield name, condition, result


def _live_runs(protocol: Protocol, todo: list[tuple[str, Condition]], stop: threading.Event) -> Runs:
    """The runs through the real services, one task's services at a time (its runs in the protocol's
    order, the ground's delay set for each); None for a run that a stop cut short."""
    tracking, acquisition = protocol.tasks()
    if (tracking, acquisition) != (TrackingTask(), AcquisitionTask()):
        raise UsageError("--live: the simulated scene shows the default protocol's tasks; this one's differ")
    models, settings = {m.name: m for m in protocol.models()}, protocol.settings()
    groups: dict[str, list[tuple[str, Condition]]] = {}
    for name, condition in todo:
        groups.setdefault(condition.task, []).append((name, condition))
    with tempfile.TemporaryDirectory(prefix="teleview-study-") as workdir:
        for task, group in groups.items():
            with live_services(Path(workdir), settings, task, stop=stop, vehicle=RigConfig().vehicle) as link:
                for name, condition in group:
                    result = live_run(
                        link,
                        condition,
                        models[name],
                        settings=settings,
                        tracking=tracking,
                        acquisition=acquisition,
                        seed=_seed(protocol, name, condition),
                        stop=stop,
                    )
                    yield name, condition, result


def _key(c: Condition) -> tuple[str, float, bool, str]:
    return c.task, c.delay_s, c.prediction, c.start if c.task == "acquisition" else ""


def _planned(protocol: Protocol, args: argparse.Namespace) -> list[tuple[str, Condition]]:
    names = [m.name for m in protocol.models()]
    unknown = sorted(set(args.operators or []) - set(names))
    if unknown:
        raise UsageError(f"--operators: no model {', '.join(unknown)} in the protocol ({', '.join(names)})")
    delays = set(args.delays or protocol.delays_s)
    if not delays <= set(protocol.delays_s):
        raise UsageError(f"--delays: the protocol's are {', '.join(f'{d:g}' for d in protocol.delays_s)}")
    return [
        (name, c)
        for name in (args.operators or names)
        for c in protocol.conditions(name)
        if (not args.tasks or c.task in args.tasks)
        and c.delay_s in delays
        and (args.prediction is None or c.prediction == (args.prediction == "on"))
    ]


def simulate_protocol(args: argparse.Namespace) -> int:
    try:
        protocol = load_protocol(args.protocol)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if not protocol.operators:
        raise UsageError(f"{args.protocol}: no operators to simulate")
    planned = _planned(protocol, args)
    results = Path(args.results)
    try:
        records = read_results(results)
    except ResultsError as exc:
        raise UsageError(str(exc)) from None
    done = {run_key(r) for r in records}
    todo = [
        (n, c)
        for n, c in planned
        if (n, c.task, c.delay_s, c.prediction, c.start if c.task == "acquisition" else "") not in done
    ]
    if len(todo) < len(planned):
        print(
            f"study simulate: {len(planned) - len(todo)} of {len(planned)} runs already in {results}",
            file=sys.stderr,
        )
    stop = wait_for_signal()
    runs = _live_runs(protocol, todo, stop) if args.live else _in_process_runs(protocol, todo)
    bar = tqdm(total=len(todo), desc="study simulate", unit="run", disable=args.no_progress, file=sys.stderr)
    try:
        for k, (name, condition, result) in enumerate(runs):
            if result is None or stop.is_set():
                print(f"study simulate: stopped; {len(records)} runs kept in {results}", file=sys.stderr)
                return 1
            result.operator, result.delay_s, result.prediction = name, condition.delay_s, condition.prediction
            result.start = condition.start if condition.task == "acquisition" else ""
            records.append(result.record(with_path=True))
            write_results(results, records)
            bar.update()
            error = "" if result.error_area_px2 is None else f", error {result.error_area_px2:.0f} px²"
            pd = "PD" if condition.prediction else "no PD"
            tqdm.write(
                f"study simulate: run {len(planned) - len(todo) + k + 1}/{len(planned)} "
                f"{name} {condition.task} {condition.delay_s:g} s {pd} "
                f"{result.start}: {result.time_s:.1f} s{error}, rating {result.rating}",
                file=sys.stderr,
            )
    except LiveError as exc:
        print(f"study simulate --live: {exc}; {len(records)} runs kept in {results}", file=sys.stderr)
        return 1
    finally:
        runs.close()  # the live services stopped, however the loop ended
        bar.close()
    _summarise(args, records, planned)
    return 0


def _summarise(
    args: argparse.Namespace, records: list[dict[str, Any]], planned: list[tuple[str, Condition]]
) -> None:
    wanted = {
        (n, c.task, c.delay_s, c.prediction, c.start if c.task == "acquisition" else "") for n, c in planned
    }
    runs = [r for r in records if run_key(r) in wanted]
    print(normalised_error_table(runs))
    if args.json:
        write_json(Path(args.json), {"runs": [{k: r[k] for k in JSON_FIELDS} for r in runs]})
