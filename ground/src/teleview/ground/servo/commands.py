"""The servo component's subcommands: ``eval servo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from teleview.common.cli import Groups


def register(groups: Groups) -> None:
    e = groups.command(
        "eval",
        "servo",
        "the seed's §6.3 simulations: cascaded Smith predictor against the P controller (t_d = 2.5 s)",
        run_eval_servo,
        group_help="offline evaluations on the simulated rig",
    )
    e.add_argument("--plots", metavar="DIR", default="out/servo", help="write the step-response plots here")
    e.add_argument("--no-plots", action="store_true", help="do not write plots")
    e.add_argument("--json", metavar="FILE", help="also write every run's figures as JSON to FILE")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_eval_servo(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from teleview.ground.servo.eval_servo import evaluate, table, write_json

    out_dir = None if args.no_plots else Path(args.plots)
    bar = tqdm(total=0, desc="simulating", unit="run", disable=args.no_progress, file=sys.stderr)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        rows, written = evaluate(out_dir=out_dir, progress=progress)
    except OSError as exc:
        print(
            f"teleview eval servo: error: cannot write plots to {out_dir}: {exc.strerror or exc}",
            file=sys.stderr,
        )
        return 2
    finally:
        bar.close()
    print(table(rows))
    for path in written:
        print(f"plot: {path}")
    if args.json:
        try:
            write_json(rows, Path(args.json))
        except OSError as exc:
            print(
                f"teleview eval servo: error: cannot write {args.json}: {exc.strerror or exc}",
                file=sys.stderr,
            )
            return 2
        print(f"figures: {args.json}")
    return 0
