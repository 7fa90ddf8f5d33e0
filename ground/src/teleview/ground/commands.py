"""The ground component's subcommands: ``ground``, ``record``, ``replay`` (the offline evaluations and
benchmarks: :mod:`teleview.ground.offline_commands`)."""

from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING

from teleview.common.cli import (
    Groups,
    UsageError,
    add_config_argument,
    add_network_arguments,
    block_until,
    config_default,
    network,
    size_argument,
    wait_for_signal,
)

if TYPE_CHECKING:
    import zenoh


def register(groups: Groups) -> None:
    from teleview.ground import offline_commands

    _register_ground(groups)
    _register_recording(groups)
    offline_commands.register(groups)


def _register_ground(groups: Groups) -> None:
    from teleview.common.sections import DISPLAY_MODES, GroundConfig

    g = groups.command(
        None, "ground", "the live predictive display: composites published on Zenoh", run_ground
    )
    add_config_argument(g, "ground")
    add_network_arguments(g)
    section = GroundConfig()

    def default(field: str) -> str:
        return config_default(section, field)

    g.add_argument(
        "--delay",
        type=float,
        metavar="S",
        help=f"display delay: hold frames until they are S seconds old {default('delay')}",
    )
    g.add_argument("--rate", type=float, metavar="HZ", help=f"display rate {default('rate')}")
    g.add_argument("--size", type=size_argument, metavar="WxH", help=f"composite size {default('size')}")
    g.add_argument(
        "--mode",
        choices=list(DISPLAY_MODES),
        help=f"compositor mode of view/composite {default('mode')}",
    )
    g.add_argument("--record", metavar="OUT.mcap", help="also record every teleview key of the vehicle")
    g.add_argument(
        "--rerun", metavar="TARGET", help="log to Rerun: spawn (a viewer), connect[:URL], or save:FILE.rrd"
    )
    g.add_argument(
        "--look-ahead",
        type=float,
        metavar="S",
        help="predict the gimbal this far past the time a composite is made: the time until the operator "
        f"sees it; 0 predicts for the time it is made {default('look_ahead')}",
    )
    g.add_argument(
        "--feed-forward",
        action=argparse.BooleanOptionalAction,
        help="predict from the gimbal commands the ground hears as well as from the attitude samples "
        f"{default('feed_forward')}",
    )
    g.add_argument(
        "--plane-m",
        type=float,
        metavar="M",
        help="the inspection plane's distance ahead, which the view is moved through when the vehicle "
        f"moves (a rangefinder's reading replaces it) {default('plane_m')}",
    )
    g.add_argument(
        "--attitude-trigger",
        action=argparse.BooleanOptionalAction,
        help="move a render (by up to 5 ms) to start just after an attitude sample arrives, and render at "
        f"once on a gimbal command; without, on the display clock only {default('attitude_trigger')}",
    )


def _register_recording(groups: Groups) -> None:
    r = groups.command(
        None, "record", "record every teleview key of a vehicle to MCAP (Foxglove opens it)", run_record
    )
    r.add_argument("out", metavar="OUT.mcap")
    add_config_argument(r)
    add_network_arguments(r)
    r.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: on Ctrl-C)")
    r.add_argument("--force", action="store_true", help="overwrite OUT.mcap if it exists (default: refuse)")

    rp = groups.command(None, "replay", "publish a recording on Zenoh with its recorded timing", run_replay)
    rp.add_argument("recording", metavar="IN.mcap")
    add_config_argument(rp)
    add_network_arguments(rp)
    rp.add_argument("--speed", type=float, default=1.0, help="timing factor; 0 publishes as fast as possible")


def run_ground(args: argparse.Namespace) -> int:
    from teleview.common.logs import setup_logging
    from teleview.common.rig import rig_for_command
    from teleview.common.session import EndpointError
    from teleview.ground.service import GroundService

    setup_logging(verbose=args.verbose)
    rig = rig_for_command(args, "ground")
    stop = wait_for_signal()
    rerun = None
    if args.rerun:
        from teleview.ground.rerun_log import RerunLogger

        try:
            rerun = RerunLogger(args.rerun, rig=rig)
        except ValueError as exc:
            raise UsageError(f"--rerun: {exc}") from None
    try:
        service = GroundService(rig, rerun=rerun, **network(args))
        service.start()
    except (EndpointError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    recorder = None
    if args.record:
        from teleview.ground.record import Recorder

        assert service.session is not None
        try:
            recorder = Recorder(service.session, vehicle=rig.vehicle, path=args.record)
        except ValueError as exc:
            service.close()
            raise UsageError(f"--record: {exc}") from None
    try:
        block_until(stop)
    finally:
        if recorder is not None:
            recorder.close()
        service.close()
    return 0


def _session_for(args: argparse.Namespace) -> zenoh.Session:
    from teleview.common.session import open_session

    return open_session(connect=args.connect, listen=args.listen, zenoh_config=args.zenoh_config)


def run_record(args: argparse.Namespace) -> int:
    import sys
    import time

    from teleview.common.logs import setup_logging
    from teleview.common.rig import rig_for_command
    from teleview.ground.record import Recorder

    setup_logging(verbose=args.verbose)
    vehicle = rig_for_command(args).vehicle
    if args.duration is not None and not 0 < args.duration <= 86400:
        raise UsageError(f"--duration must be within 0..86400 s, got {args.duration}")
    if os.path.exists(args.out) and not args.force:
        raise UsageError(f"{args.out} exists: record refuses to overwrite it without --force")
    stop = wait_for_signal()
    session = _session_for(args)
    try:
        recorder = Recorder(session, vehicle=vehicle, path=args.out, overwrite=args.force)
    except ValueError as exc:
        session.close()
        raise UsageError(f"{args.out}: {exc}") from None
    print(f"teleview record: recording teleview/{vehicle}/** to {args.out}", file=sys.stderr, flush=True)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.wait(0.2):  # wakes to notice a signal or the end of the duration
            if deadline is not None and time.monotonic() >= deadline:
                break
    finally:
        recorder.close()
        session.close()
    counts = dict(sorted(recorder.counts.items()))
    print(f"teleview record: {sum(counts.values())} messages: {counts}", file=sys.stderr, flush=True)
    return 0


def run_replay(args: argparse.Namespace) -> int:
    import sys

    from mcap.exceptions import McapError

    from teleview.common.logs import setup_logging
    from teleview.ground.record import replay

    setup_logging(verbose=args.verbose)
    if args.speed < 0:
        raise UsageError(f"--speed must be >= 0, got {args.speed}")
    stop = wait_for_signal()
    session = _session_for(args)
    try:
        print(f"teleview replay: publishing {args.recording}", file=sys.stderr, flush=True)
        counts = replay(args.recording, session, speed=args.speed, stop=stop)
    except (ValueError, McapError) as exc:
        raise UsageError(f"{args.recording}: {exc}") from None
    finally:
        session.close()
    print(
        f"teleview replay: {sum(counts.values())} messages: {dict(sorted(counts.items()))}",
        file=sys.stderr,
        flush=True,
    )
    return 0
