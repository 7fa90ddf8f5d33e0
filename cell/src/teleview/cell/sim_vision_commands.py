"""``teleview servo-sim-vision``: the simulated cell's vision as a service of its own (the arm's pose,
published t_d late), for the servo loop to take as its poses."""

from __future__ import annotations

import argparse

from teleview.common.cli import Groups, UsageError, add_network_arguments


def register_sim_vision(groups: Groups) -> None:
    v = groups.command(
        None, "servo-sim-vision", "the simulated cell's vision: the arm's pose, t_d late", run_sim_vision
    )
    add_network_arguments(v, serves="cell")
    v.add_argument(
        "--vision-delay",
        type=float,
        default=2.5,
        metavar="S",
        help="the vision dead time: each pose is published S seconds after the arm was at it",
    )


def run_sim_vision(args: argparse.Namespace) -> int:
    from teleview.cell.service import SimVision
    from teleview.common.cli import block_until, network, wait_for_signal
    from teleview.common.logs import setup_logging
    from teleview.common.rig import rig_for_command

    setup_logging(verbose=args.verbose)
    if not 0 <= args.vision_delay <= 60:
        raise UsageError(f"--vision-delay must be within 0..60 s, got {args.vision_delay}")
    cell = rig_for_command(args, "servo").servo.cell
    stop = wait_for_signal()
    vision = SimVision(cell, delay_s=args.vision_delay, **network(args))
    vision.start()
    try:
        block_until(stop)
    finally:
        vision.close()
    return 0
