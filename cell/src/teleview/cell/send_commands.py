"""``teleview servo start|stop|goal``: a command to a running servo cell, signed as the operator's server
signs the gimbal's (the host's Zenoh TLS identity, stamped for the cell's clock and boot), so a cell
that takes commands from named senders only takes it from this host."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from teleview.cell.cli_args import pose_argument
from teleview.common.cli import UsageError, add_config_argument, add_network_arguments

if TYPE_CHECKING:
    import zenoh

    from teleview.common.clock import RemoteClock

#: How long to wait for the cell's clock (its boot, which the command is signed for).
CELL_WAIT_S = 10.0


def register_send(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    for name, text in (
        ("start", "start the servo (it starts stopped, and a restarted servo waits for this)"),
        ("stop", "stop the arm, with a reason the cell's state and log keep"),
        ("goal", "start the servo towards a new goal pose"),
    ):
        p = sub.add_parser(name, help=text, description=f"{text.capitalize()}.")
        p.set_defaults(run=run_send, action=name)
        add_config_argument(p, "servo")
        add_network_arguments(p, serves="cell")
        if name == "goal":
            p.add_argument("pose", type=pose_argument, metavar="X,Y,Z,RX,RY,RZ", help="metres, degrees")
        if name == "stop":
            p.add_argument("--reason", default="stopped from the command line", help="why, for the log")


def cell_clock(session: zenoh.Session, key: str) -> RemoteClock | None:
    """The cell's clock once it answered, or None after :data:`CELL_WAIT_S`."""
    from teleview.common.clock import RemoteClock

    clock = RemoteClock(key)
    return clock if clock.reach(session, CELL_WAIT_S) else None


def run_send(args: argparse.Namespace) -> int:
    from teleview.cell.pose import ur_pose
    from teleview.common import keys, messages
    from teleview.common.command_auth import signer_for
    from teleview.common.rig import rig_for_command
    from teleview.common.session import COMMANDS, open_session, publisher

    cell = rig_for_command(args, "servo").servo.cell
    goal = None if args.action != "goal" else tuple(float(v) for v in ur_pose(args.pose))
    cmd = messages.ServoCommand(
        action="stop" if args.action == "stop" else "start",
        source="teleview servo",
        reason=getattr(args, "reason", ""),
        goal=goal,  # type: ignore[arg-type]
    )
    signer = signer_for(args.zenoh_config)
    session = open_session(connect=args.connect, listen=args.listen, zenoh_config=args.zenoh_config)
    try:
        clock = cell_clock(session, keys.clock(cell))
        if clock is None:
            raise UsageError(
                f"servo {cell} did not answer on {keys.clock(cell)} in {CELL_WAIT_S:g} s: is it up?"
            )
        payload = messages.encode(cmd)
        key = keys.servo_cmd(cell)
        attachment = None if signer is None else signer.attachment(key, payload, receiver=clock)
        pub = publisher(session, key, COMMANDS)
        pub.put(payload, attachment=attachment)
        pub.undeclare()
    finally:
        session.close()
    signed = "signed" if signer is not None else "unsigned (no TLS identity in --zenoh-config)"
    print(f"teleview servo {args.action}: sent to {cell}, {signed}", file=sys.stderr)
    return 0
