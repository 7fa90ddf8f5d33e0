"""``teleview study``: seed 000's usability study — simulated operators through the whole protocol
(``simulate``), seed 000's figures and tables from results (``report``), and the task targets to print or
to put in the simulated scene (``targets``)."""

from __future__ import annotations

import argparse

from teleview.common.cli import Groups, UsageError

GROUP = "study"
GROUP_HELP = (
    "the usability study (seed 000 §VII): tracking and target acquisition with and without prediction"
)


def register(groups: Groups) -> None:
    s = groups.command(
        GROUP,
        "simulate",
        "simulated operators through the study's protocol, in-process on a simulated clock (the real "
        "history, compositor and delay line), or --live through the services; resumable: runs already "
        "in --results are kept",
        run_simulate,
        group_help=GROUP_HELP,
    )
    s.add_argument("--protocol", metavar="FILE", help="the protocol YAML (default: seed 000's)")
    s.add_argument(
        "--results", required=True, metavar="FILE.jsonl", help="every run with its path, one per line"
    )
    s.add_argument("--json", metavar="FILE", help='also the runs\' scores as {"runs": [...]}')
    s.add_argument("--operators", nargs="+", metavar="NAME", help="only these operator models (default: all)")
    s.add_argument("--tasks", nargs="+", choices=("tracking", "acquisition"), help="only these tasks")
    s.add_argument("--delays", nargs="+", type=float, metavar="S", help="only these of the protocol's delays")
    s.add_argument("--prediction", choices=("on", "off"), help="only the runs with prediction on, or off")
    s.add_argument(
        "--live",
        action="store_true",
        help="through the real onboard and ground services on this machine, in real time (the simulated "
        "rig, the task in its scene; one run at a time, so the whole protocol takes about an hour)",
    )
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    r = groups.command(
        GROUP,
        "report",
        "seed 000's figures (ratings, times, paths) and Table 3 (normalised error) from study results, "
        "as PNG and a Markdown and HTML report",
        run_report,
    )
    r.add_argument("results", nargs="+", metavar="RESULTS.jsonl", help="results of study simulate")
    r.add_argument("--out", required=True, metavar="DIR", help="where the report goes (made)")
    r.add_argument("--protocol", metavar="FILE", help="the protocol the runs followed (its tasks' geometry)")
    t = groups.command(GROUP, "targets", "the two tasks' targets as PNG, to print or to show", run_targets)
    t.add_argument("--protocol", metavar="FILE", help="the protocol YAML (default: seed 000's)")
    t.add_argument("--dpi", type=float, default=150.0, help="print resolution (the targets at full size)")
    t.add_argument("--out", required=True, metavar="DIR", help="where the PNGs go (made)")

    _register_session(groups)


def _register_session(groups: Groups) -> None:
    from teleview.operator.commands import page_arguments

    s = groups.command(
        GROUP,
        "run",
        "one participant's session on the operator page: the rater calibration (examples with their "
        "baseline ratings, then checks within one unit), then the protocol's runs in the participant's "
        "order, each one's delay set on the ground and not shown; resumable from --results",
        run_session,
    )
    page_arguments(s)
    s.add_argument("--protocol", metavar="FILE", help="the study's protocol (default: seed 000's)")
    s.add_argument("--participant", required=True, help="who is taking part (a name or a code)")
    s.add_argument(
        "--order",
        type=int,
        metavar="K",
        help="the participant's row of the protocol's balanced order (give participants 0, 1, 2, ... in "
        "turn; default: a row from the name)",
    )
    s.add_argument(
        "--results", required=True, metavar="RESULTS.jsonl", help="every run with its path (kept whole)"
    )
    s.set_defaults(session=True, study=None, vehicles=None)


def run_session(args: argparse.Namespace) -> int:
    """The operator page, with the study's desk as its observer in session mode."""
    from teleview.operator.commands import run_operator

    if args.order is not None and args.order < 0:
        raise UsageError(f"--order must be 0 or more, got {args.order}")
    return run_operator(args)


def run_simulate(args: argparse.Namespace) -> int:
    from teleview.study.run_protocol import simulate_protocol

    return simulate_protocol(args)


def run_report(args: argparse.Namespace) -> int:
    from teleview.study.report import make_report

    return make_report(args)


def run_targets(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cv2

    from teleview.common.config import ConfigError
    from teleview.common.study_tasks import acquisition_picture, tracking_picture
    from teleview.study.protocol import load_protocol

    if not 30 <= args.dpi <= 1200:
        raise UsageError(f"--dpi must be within 30..1200, got {args.dpi}")
    try:
        tracking, acquisition = load_protocol(args.protocol).tasks()
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mpp = 0.0254 / args.dpi
    for name, picture in (
        ("tracking.png", tracking_picture(tracking, mpp)),
        ("acquisition.png", acquisition_picture(acquisition, mpp)),
    ):
        cv2.imwrite(str(out / name), picture)
        print(f"study targets: {out / name} ({picture.shape[1]}x{picture.shape[0]} px at {args.dpi:g} dpi)")
    return 0
