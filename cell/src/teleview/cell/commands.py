"""The servo component's subcommands: ``servo`` (its ``teach`` in :mod:`.teach_commands`, its ``start``,
``stop`` and ``goal`` in :mod:`.send_commands`), ``servo-sim-vision`` and ``eval servo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from teleview.cell.cli_args import (
    add_mount_argument,
    add_pair_arguments,
    dead_time_argument,
    mount_matrix,
    pair_geometry,
    pose_argument,
)
from teleview.common.cell_devices import SimRobotConfig, robot_flag
from teleview.common.cli import (
    Groups,
    UsageError,
    add_config_argument,
    add_network_arguments,
    config_default,
    device_flag,
)
from teleview.common.command_auth import verifier_for
from teleview.common.sections import ServoConfig

if TYPE_CHECKING:
    pass


def register(groups: Groups) -> None:
    register_service(groups)
    e = groups.command(
        "eval",
        "servo",
        "seed 001's §6.3 simulations: cascaded Smith predictor against the P controller (t_d = 2.5 s)",
        run_eval_servo,
        group_help="offline evaluations on the simulated rig",
    )
    e.add_argument("--plots", metavar="DIR", default="out/servo", help="write the step-response plots here")
    e.add_argument("--no-plots", action="store_true", help="do not write plots")
    e.add_argument("--json", metavar="FILE", help="also write every run's figures as JSON to FILE")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    b = groups.command(
        "bench",
        "servo-vision",
        "the servo's image front end per stereo pair on the simulated cell: time and pose error",
        run_bench_vision,
    )
    b.add_argument("--pairs", type=int, default=50, help="how many pairs (random poses near the goal)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_eval_servo(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from teleview.cell.eval_servo import evaluate, table, write_json

    out_dir = None if args.no_plots else Path(args.plots)
    if out_dir is not None:  # before the simulations, not after
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot write plots to {out_dir}: {exc.strerror or exc}") from None
    if args.json and not Path(args.json).resolve().parent.is_dir():
        raise UsageError(f"cannot write {args.json}: no folder {Path(args.json).parent}")
    bar = tqdm(total=0, desc="simulating", unit="run", disable=args.no_progress, file=sys.stderr)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        rows, written = evaluate(out_dir=out_dir, progress=progress)
    except OSError as exc:
        raise UsageError(f"cannot write plots to {out_dir}: {exc.strerror or exc}") from None
    finally:
        bar.close()
    print(table(rows))
    for path in written:
        print(f"plot: {path}")
    if args.json:
        try:
            write_json(rows, Path(args.json))
        except OSError as exc:
            raise UsageError(f"cannot write {args.json}: {exc.strerror or exc}") from None
        print(f"figures: {args.json}")
    return 0


def run_bench_vision(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from teleview.cell.bench_vision import bench

    if args.pairs < 1:
        raise UsageError(f"--pairs must be at least 1, got {args.pairs}")
    with tqdm(total=args.pairs, desc="pairs", disable=args.no_progress, file=sys.stderr) as bar:

        def progress(done: int) -> None:
            bar.update(done - bar.n)

        figures = bench(args.pairs, progress=progress)
    print(figures.table())
    return 0


def register_service(groups: Groups) -> None:
    from teleview.cell.sim_vision_commands import register_sim_vision

    _register_servo(groups)
    register_sim_vision(groups)


def _register_servo(groups: Groups) -> None:
    s = groups.command(
        None,
        "servo",
        "the servo loop as a Zenoh service (stereo pairs or vision poses in, TCP speed out)",
        run_servo,
    )
    add_config_argument(s, "servo")
    add_network_arguments(s, serves="cell")
    s.add_argument(
        "--robot",
        type=device_flag(robot_flag),
        metavar="sim|ur:HOST",
        help=f"the arm: simulated, or a UR via ur_rtde {_default('robot')}",
    )
    s.add_argument(
        "--vision",
        choices=("stereo", "pose"),
        help="stereo: measure the pose here from the pairs on stereo/jpeg (needs --teach); pose: take the "
        f"poses another service publishes on servo/pose {_default('vision')}",
    )
    s.add_argument(
        "--teach", metavar="TEACH.yaml", help="what `teleview servo teach` stored (--vision stereo)"
    )
    add_pair_arguments(s)
    add_mount_argument(s)
    s.add_argument(
        "--goal",
        type=pose_argument,
        metavar="X,Y,Z,RX,RY,RZ",
        help="desired TCP pose: metres, degrees (if not given: the config's, else the teach file's "
        f"desired_tcp, else {','.join(f'{v:g}' for v in DEFAULT_GOAL)})",
    )
    s.add_argument(
        "--start",
        type=pose_argument,
        metavar="X,Y,Z,RX,RY,RZ",
        help="the simulated arm's initial TCP pose: metres, degrees (default: the config's robot.start, "
        f"{','.join(f'{v:g}' for v in SimRobotConfig().start)})",
    )
    s.add_argument(
        "--start-running",
        action="store_const",
        const=True,  # None when not given: the config's servo.start_running stands
        help="start on vision's first pose, no start command needed: a simulated cell only "
        "(servo.start_running)",
    )
    _add_controller_arguments(s)
    from teleview.cell.send_commands import register_send
    from teleview.cell.teach_commands import register_teach

    sub = s.add_subparsers(title="commands", metavar="COMMAND", required=False)
    register_teach(sub)
    register_send(sub)


def _default(field: str) -> str:
    return config_default(ServoConfig(), field)


def _add_controller_arguments(s: argparse.ArgumentParser) -> None:
    """The controller and its tuning (seed 001: the cascaded Smith predictor)."""
    s.add_argument("--controller", choices=("smith", "p"), help=f"the controller {_default('controller')}")
    s.add_argument("--lam", type=float, help=f"λ, the set-point time constant, s {_default('lam')}")
    s.add_argument("--t-d", type=float, help=f"the vision dead time the tuning assumes, s {_default('t_d')}")
    s.add_argument(
        "--dead-time",
        type=dead_time_argument,
        metavar="auto|SECONDS",
        help="the predictor model's dead time t_m: auto, each pose's measured age (its pair's capture to "
        f"the command), or a fixed one {_default('dead_time')}",
    )
    s.add_argument(
        "--vision-timeout",
        type=float,
        help=f"stop when no pose came for this long, s {_default('vision_timeout')}",
    )


DEFAULT_GOAL = (0.3, 0.1, 0.4, 0.0, 0.0, 0.0)


def run_servo(args: argparse.Namespace) -> int:
    import msgspec

    from teleview.cell.loop import LoopSettings
    from teleview.cell.pose import ur_pose
    from teleview.cell.robot.factory import make_robot
    from teleview.cell.service import ServoService
    from teleview.cell.stereo import StereoError
    from teleview.cell.vision import StereoVision, Taught, TeachError
    from teleview.common.cli import block_until, network, wait_for_signal
    from teleview.common.config import ConfigError
    from teleview.common.logs import setup_logging
    from teleview.common.rig import rig_for_command

    setup_logging(verbose=args.verbose)
    servo = rig_for_command(args, "servo").servo
    if args.start is not None and isinstance(servo.robot, SimRobotConfig):
        servo = msgspec.structs.replace(servo, robot=SimRobotConfig(start=args.start))
    config = LoopSettings.of(servo)
    vision = None
    goal = ur_pose(servo.goal if servo.goal is not None else DEFAULT_GOAL)
    if servo.vision == "stereo":
        if not servo.teach:
            raise UsageError("--vision stereo needs --teach TEACH.yaml (from `teleview servo teach`)")
        try:
            taught = Taught.load(servo.teach)
            if servo.goal is None and taught.desired_tcp is not None:
                goal = taught.desired_tcp
            # The pair's size is known once the first arrives; an ideal pair's centre is taken from the
            # teach file's image size.
            geometry = pair_geometry(args, taught.image_size, calib=servo.calib)
            mount = mount_matrix(servo.camera_mount)
            vision = StereoVision(taught, geometry, mount=mount, desired_tcp=goal)
        except (ConfigError, TeachError, StereoError) as exc:
            raise UsageError(str(exc)) from None
    robot = make_robot(servo.robot, control_hz=config.control_hz)
    verifier = verifier_for(
        servo.command_senders, servo.command_ca, args.zenoh_config, field="servo", refuse_without_senders=True
    )
    stop = wait_for_signal()
    service = ServoService(servo, robot, goal, vision=vision, verifier=verifier, **network(args))
    service.start()
    try:
        block_until(stop)
    finally:
        service.close()
    return 0
