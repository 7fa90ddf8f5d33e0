"""The servo component's subcommands: ``servo`` (and ``servo teach``), ``servo-sim-vision`` and
``eval servo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from teleview.common.cli import Groups, add_network_arguments, command_error
from teleview.ground.servo.cli_args import (
    add_mount_argument,
    add_pair_arguments,
    dead_time_argument,
    mount_matrix,
    pair_geometry,
    pose_argument,
)

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray


def register(groups: Groups) -> None:
    register_service(groups)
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

    from teleview.ground.servo.eval_servo import evaluate, table, write_json

    out_dir = None if args.no_plots else Path(args.plots)
    bar = tqdm(total=0, desc="simulating", unit="run", disable=args.no_progress, file=sys.stderr)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        rows, written = evaluate(out_dir=out_dir, progress=progress)
    except OSError as exc:
        return command_error("eval servo", f"cannot write plots to {out_dir}: {exc.strerror or exc}")
    finally:
        bar.close()
    print(table(rows))
    for path in written:
        print(f"plot: {path}")
    if args.json:
        try:
            write_json(rows, Path(args.json))
        except OSError as exc:
            return command_error("eval servo", f"cannot write {args.json}: {exc.strerror or exc}")
        print(f"figures: {args.json}")
    return 0


def run_bench_vision(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from teleview.ground.servo.bench_vision import bench

    if args.pairs < 1:
        return command_error("bench servo-vision", f"--pairs must be at least 1, got {args.pairs}")
    with tqdm(total=args.pairs, desc="pairs", disable=args.no_progress, file=sys.stderr) as bar:

        def progress(done: int) -> None:
            bar.update(done - bar.n)

        figures = bench(args.pairs, progress=progress)
    print(figures.table())
    return 0


def register_service(groups: Groups) -> None:
    _register_servo(groups)
    _register_servo_sim_vision(groups)


def _register_servo(groups: Groups) -> None:
    s = groups.command(
        None,
        "servo",
        "the servo loop as a Zenoh service (stereo pairs or vision poses in, TCP speed out)",
        run_servo,
    )
    add_network_arguments(s)
    s.add_argument("--cell", default="cell1", help="cell id in the key expressions")
    s.add_argument(
        "--robot", default="sim", metavar="sim|ur:HOST", help="the arm: simulated, or a UR via ur_rtde"
    )
    s.add_argument(
        "--vision",
        choices=("stereo", "pose"),
        default="stereo",
        help="stereo: measure the pose here from the pairs on stereo/jpeg (needs --teach); pose: take the "
        "poses another service publishes on servo/pose",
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
        help="desired TCP pose: metres, degrees (if not given: the teach file's desired_tcp, else "
        "0.3,0.1,0.4,0,0,0)",
    )
    s.add_argument(
        "--start",
        type=pose_argument,
        default="0.4,0.1,0.4,0,0,15",
        metavar="X,Y,Z,RX,RY,RZ",
        help="the simulated arm's initial TCP pose: metres, degrees",
    )
    _add_controller_arguments(s)
    _register_teach(s.add_subparsers(title="commands", metavar="COMMAND", required=False))


def _add_controller_arguments(s: argparse.ArgumentParser) -> None:
    """The controller and its tuning (seed 001: the cascaded Smith predictor)."""
    s.add_argument("--controller", choices=("smith", "p"), default="smith")
    s.add_argument("--lam", type=float, default=2.0, help="λ, the set-point time constant, s")
    s.add_argument("--t-d", type=float, default=2.5, help="the vision dead time the tuning assumes, s")
    s.add_argument(
        "--dead-time",
        type=dead_time_argument,
        default="auto",
        metavar="auto|SECONDS",
        help="the predictor model's dead time t_m: auto, each pose's measured age (its pair's capture to "
        "the command), or a fixed one",
    )
    s.add_argument(
        "--vision-timeout", type=float, default=0.5, help="stop when no pose came for this long, s"
    )


def _register_teach(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    t = sub.add_parser(
        "teach",
        help="the teaching stage: store the target's descriptors and desired points from a view",
        description="Store the reference colour intensity and distribution (seed eq. 2.1, 2.3) of the "
        "segment under --at in the left image and, from a stereo pair, the desired points (the three "
        "feature points of teleview.ground.servo.features), as YAML for `teleview servo --teach`.",
    )
    t.set_defaults(run=run_teach)
    t.add_argument(
        "images",
        nargs="+",
        metavar="IMAGE",
        help="the target in the desired pose: a left image, or side-by-side pairs with --side-by-side "
        "(several pairs of the same view: their points are averaged)",
    )
    t.add_argument("--side-by-side", action="store_true", help="each IMAGE holds both halves of a pair")
    t.add_argument("--right", metavar="RIGHT", help="the right image of a pair given as two files")
    t.add_argument("--at", required=True, metavar="X,Y", help="a pixel on the target, in the left image")
    t.add_argument("--out", required=True, metavar="TEACH.yaml")
    t.add_argument(
        "--tcp",
        type=pose_argument,
        metavar="X,Y,Z,RX,RY,RZ",
        help="the TCP pose the view was taken at (m, degrees): becomes the servo's goal",
    )
    t.add_argument("--points", metavar="X,Y,Z;X,Y,Z;X,Y,Z", help="desired points, metres (a single image)")
    add_pair_arguments(t)
    t.add_argument("--t-color", type=float, default=0.15, help="classifier threshold (2.2)")
    t.add_argument("--t-sigma", type=float, default=0.65, help="online-correction threshold (2.4)")


def _register_servo_sim_vision(groups: Groups) -> None:
    v = groups.command(
        None, "servo-sim-vision", "the simulated cell's vision: the arm's pose, t_d late", run_sim_vision
    )
    add_network_arguments(v)
    v.add_argument("--cell", default="cell1")
    v.add_argument("--delay", type=float, default=2.5, help="vision dead time, s")


DEFAULT_GOAL = (0.3, 0.1, 0.4, 0.0, 0.0, 0.0)


def run_servo(args: argparse.Namespace) -> int:
    import numpy as np

    from teleview.common.cli import block_until, wait_for_signal
    from teleview.common.config import ConfigError
    from teleview.common.logs import setup_logging
    from teleview.ground.servo.loop import ServoConfig
    from teleview.ground.servo.robot.base import Robot
    from teleview.ground.servo.robot.sim import SimRobot
    from teleview.ground.servo.robot.ur_rtde import UrRtdeRobot
    from teleview.ground.servo.service import ServoService
    from teleview.ground.servo.stereo import StereoError
    from teleview.ground.servo.vision import StereoVision, Taught, TeachError

    def fail(message: str) -> int:
        return command_error("servo", message)

    setup_logging(verbose=args.verbose)
    config = ServoConfig(
        controller=args.controller,
        lam=args.lam,
        t_d=args.t_d,
        t_m=args.dead_time,
        vision_timeout_s=args.vision_timeout,
    )
    vision = None
    goal = np.array(args.goal if args.goal is not None else DEFAULT_GOAL)
    if args.vision == "stereo":
        if not args.teach:
            return fail("--vision stereo needs --teach TEACH.yaml (from `teleview servo teach`)")
        try:
            taught = Taught.load(args.teach)
            if args.goal is None and taught.desired_tcp is not None:
                goal = taught.desired_tcp
            # The pair's size is known once the first arrives; an ideal pair's centre is taken from the
            # teach file's image size.
            vision = StereoVision(
                taught, pair_geometry(args, taught.image_size), mount=mount_matrix(args), desired_tcp=goal
            )
        except (ConfigError, TeachError, StereoError) as exc:
            return fail(str(exc))
    robot: Robot
    if args.robot == "sim":
        robot = SimRobot(np.array(args.start), dt=1.0 / config.control_hz)
    elif args.robot.startswith("ur:") and len(args.robot) > 3:
        robot = UrRtdeRobot(args.robot[3:], control_period_s=1.0 / config.control_hz)
    else:
        return fail(f"--robot {args.robot!r}: sim or ur:HOST")
    stop = wait_for_signal()
    service = ServoService(
        args.cell, robot, goal, config, connect=args.connect, listen=args.listen, vision=vision
    )
    service.start()
    try:
        block_until(stop)
    finally:
        service.close()
    return 0


def run_sim_vision(args: argparse.Namespace) -> int:
    from teleview.common.cli import block_until, wait_for_signal
    from teleview.common.logs import setup_logging
    from teleview.ground.servo.service import SimVision

    setup_logging(verbose=args.verbose)
    stop = wait_for_signal()
    vision = SimVision(args.cell, delay_s=args.delay, connect=args.connect)
    vision.start()
    try:
        block_until(stop)
    finally:
        vision.close()
    return 0


def _read_image(path: str) -> NDArray[np.uint8]:
    """A colour image; :class:`ValueError` naming the file if it cannot be read."""
    import cv2
    import numpy as np

    if not Path(path).is_file():
        raise ValueError(f"{path} does not exist")
    image = cv2.imread(path, cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path} is not an image OpenCV can read")
    return np.asarray(image, np.uint8)


def _teach_arguments(args: argparse.Namespace) -> tuple[tuple[int, int], list[list[float]] | None]:
    """The taught pixel and the optional desired points; ValueError naming the flag that is wrong."""
    try:
        x, y = (int(v) for v in args.at.split(","))
    except ValueError:
        raise ValueError(f"--at {args.at!r}: expected X,Y pixel coordinates") from None
    points = None
    if args.points:
        try:
            points = [[float(v) for v in p.split(",")] for p in args.points.split(";")]
        except ValueError:
            raise ValueError(f"--points {args.points!r}: expected three X,Y,Z separated by ';'") from None
        if len(points) != 3 or any(len(p) != 3 for p in points):
            raise ValueError("--points: three points of three coordinates")
    if args.right and (args.side_by_side or len(args.images) > 1):
        raise ValueError("--right goes with one left IMAGE, not with --side-by-side or several images")
    if len(args.images) > 1 and not args.side_by_side:
        raise ValueError("several images are several pairs: give --side-by-side")
    return (x, y), points


def _teach_pairs(args: argparse.Namespace) -> list[tuple[NDArray[np.uint8], NDArray[np.uint8] | None]]:
    """The images to teach from, as (left, right or None) pairs."""
    from teleview.ground.servo.camera.base import split

    pairs: list[tuple[NDArray[np.uint8], NDArray[np.uint8] | None]] = []
    for path in args.images:
        image = _read_image(path)
        if args.side_by_side:
            pairs.append(split(image))
        else:
            pairs.append((image, _read_image(args.right) if args.right else None))
    return pairs


def run_teach(args: argparse.Namespace) -> int:
    import numpy as np

    from teleview.ground.servo.camera.base import StereoCameraError
    from teleview.ground.servo.stereo import StereoError
    from teleview.ground.servo.vision import teach

    def fail(message: str) -> int:
        return command_error("servo teach", message)

    try:
        (x, y), points = _teach_arguments(args)
        pairs = _teach_pairs(args)
        left0 = pairs[0][0]
        stereo = pairs[0][1] is not None
        geometry = pair_geometry(args, (left0.shape[1], left0.shape[0])) if stereo else None
        taught = [
            teach(left, right, (x, y), geometry, t_color=args.t_color, t_sigma=args.t_sigma)
            for left, right in pairs
        ]
    except (ValueError, StereoCameraError, StereoError) as exc:
        return fail(str(exc))
    rec, mask, _ = taught[0]
    extra: dict[str, object] = {
        "pixels": int(mask.sum()),
        "image_size": [int(left0.shape[1]), int(left0.shape[0])],
    }
    if stereo:
        found = np.mean([p for _, _, p in taught if p is not None], axis=0)
        extra["desired_points"] = np.round(found, 7).tolist()
        if points is not None:
            return fail("--points goes with a single image: a pair gives its own points")
    elif points is not None:
        extra["desired_points"] = points
    if args.tcp is not None:
        extra["desired_tcp"] = [round(v, 7) for v in args.tcp]
    try:
        rec.save(args.out, **extra)
    except OSError as exc:
        return fail(f"cannot write {args.out}: {exc.strerror or exc}")
    print(
        f"taught: intensity {rec.reference.intensity:.1f}, "
        f"sigma {[round(v, 2) for v in rec.reference.sigma]}, {int(mask.sum())} px"
        + (f", points from {len(taught)} pair(s)" if stereo else "")
        + f" -> {args.out}"
    )
    return 0
