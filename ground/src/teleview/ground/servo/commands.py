"""The servo component's subcommands: ``eval servo`` and ``stereo disparity``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from teleview.common.cli import Groups, command_error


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

    d = groups.command(
        "stereo",
        "disparity",
        "disparity of a stereo pair by block matching over two ranges combined (seed 001, eq. 3.13)",
        run_stereo_disparity,
        group_help="stereo tools for the servo camera pair",
    )
    d.add_argument("left", metavar="LEFT", help="left image")
    d.add_argument("right", metavar="RIGHT", help="right image")
    d.add_argument(
        "--out", required=True, metavar="DISP.npy", help="disparity, float32 pixels, NaN where invalid"
    )
    d.add_argument(
        "--calib", metavar="FILE", help="calibration YAML (k1, d1, k2, d2, r, t, size); none: rectified"
    )
    d.add_argument(
        "--ranges",
        nargs="+",
        default=["0:128", "64:192"],
        metavar="MIN:COUNT",
        help="disparity search ranges, the first preferred (COUNT a multiple of 16)",
    )
    d.add_argument("--block", type=int, default=15, help="block size, odd, >= 5")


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


def run_stereo_disparity(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from teleview.ground.servo.stereo import Calibration, Rectifier, StereoError, disparity

    def fail(message: str) -> int:
        return command_error("stereo disparity", message)

    try:
        ranges = tuple((int(lo), int(n)) for lo, n in (r.split(":") for r in args.ranges))
    except ValueError:
        return fail(f"--ranges {' '.join(args.ranges)}: expected MIN:COUNT pairs such as 0:128")
    images = []
    for path in (args.left, args.right):
        if not Path(path).is_file():
            return fail(f"{path} does not exist")
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            return fail(f"{path} is not an image OpenCV can read")
        images.append(np.asarray(img, np.uint8))
    try:
        left, right = images
        if args.calib:
            left, right = Rectifier(Calibration.load(args.calib))(left, right)
        disp = disparity(left, right, ranges=ranges, block=args.block)
        np.save(args.out, disp)
    except StereoError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"cannot write {args.out}: {exc.strerror or exc}")
    valid = np.isfinite(disp)
    print(
        f"disparity {disp.shape[1]}x{disp.shape[0]}: {valid.mean() * 100:.1f} % valid, "
        f"median {float(np.nanmedian(disp)) if valid.any() else float('nan'):.2f} px -> {args.out}"
    )
    return 0


def _six_floats(text: str) -> tuple[float, ...]:
    """``x,y,z,rx,ry,rz`` in metres and degrees (rotation vector components)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected six numbers x,y,z,rx,ry,rz, got {text!r}") from None
    if len(values) != 6:
        raise argparse.ArgumentTypeError(f"expected six numbers x,y,z,rx,ry,rz, got {len(values)}")
    import math

    return (*values[:3], *(math.radians(v) for v in values[3:]))


def register_service(groups: Groups) -> None:
    from teleview.common.cli import add_network_arguments

    s = groups.command(
        None, "servo", "the servo loop as a Zenoh service (vision pose in, TCP speed out)", run_servo
    )
    add_network_arguments(s)
    s.add_argument("--cell", default="cell1", help="cell id in the key expressions")
    s.add_argument(
        "--robot", default="sim", metavar="sim|ur:HOST", help="the arm: simulated, or a UR via ur_rtde"
    )
    s.add_argument(
        "--goal",
        type=_six_floats,
        default="0.3,0.1,0.4,0,0,0",
        metavar="X,Y,Z,RX,RY,RZ",
        help="desired TCP pose: metres, degrees",
    )
    s.add_argument(
        "--start",
        type=_six_floats,
        default="0.4,0.1,0.4,0,0,15",
        metavar="X,Y,Z,RX,RY,RZ",
        help="the simulated arm's initial TCP pose: metres, degrees",
    )
    s.add_argument("--controller", choices=("smith", "p"), default="smith")
    s.add_argument("--lam", type=float, default=2.0, help="λ, the set-point time constant, s")
    s.add_argument("--t-d", type=float, default=2.5, help="the vision dead time the tuning assumes, s")
    s.add_argument("--t-m", type=float, help="the predictor model's dead time, s (default: --t-d)")
    s.add_argument(
        "--vision-timeout", type=float, default=0.5, help="stop when no pose came for this long, s"
    )
    sub = s.add_subparsers(title="commands", metavar="COMMAND", required=False)
    t = sub.add_parser(
        "teach",
        help="the teaching stage: store the target's descriptors from an image",
        description="Store the reference colour intensity and distribution (seed eq. 2.1, 2.3) of the "
        "segment under --at, and the desired pose points if given, as YAML.",
    )
    t.set_defaults(run=run_teach)
    t.add_argument("image", metavar="IMAGE", help="an image of the target in the desired pose")
    t.add_argument("--at", required=True, metavar="X,Y", help="a pixel on the target")
    t.add_argument("--out", required=True, metavar="TEACH.yaml")
    t.add_argument("--points", metavar="X,Y,Z;X,Y,Z;X,Y,Z", help="the desired pose points, metres")
    t.add_argument("--t-color", type=float, default=0.15, help="classifier threshold (2.2)")
    t.add_argument("--t-sigma", type=float, default=0.65, help="online-correction threshold (2.4)")
    v = groups.command(
        None, "servo-sim-vision", "the simulated cell's vision: the arm's pose, t_d late", run_sim_vision
    )
    add_network_arguments(v)
    v.add_argument("--cell", default="cell1")
    v.add_argument("--delay", type=float, default=2.5, help="vision dead time, s")


def run_servo(args: argparse.Namespace) -> int:
    import numpy as np

    from teleview.common.cli import block_until, wait_for_signal
    from teleview.common.logs import setup_logging
    from teleview.ground.servo.loop import ServoConfig
    from teleview.ground.servo.robot.base import Robot
    from teleview.ground.servo.robot.sim import SimRobot
    from teleview.ground.servo.robot.ur_rtde import UrRtdeRobot
    from teleview.ground.servo.service import ServoService

    setup_logging(verbose=args.verbose)
    config = ServoConfig(
        controller=args.controller,
        lam=args.lam,
        t_d=args.t_d,
        t_m=args.t_d if args.t_m is None else args.t_m,
        vision_timeout_s=args.vision_timeout,
    )
    robot: Robot
    if args.robot == "sim":
        robot = SimRobot(np.array(args.start), dt=1.0 / config.control_hz)
    elif args.robot.startswith("ur:") and len(args.robot) > 3:
        robot = UrRtdeRobot(args.robot[3:], control_period_s=1.0 / config.control_hz)
    else:
        return command_error("servo", f"--robot {args.robot!r}: sim or ur:HOST")
    stop = wait_for_signal()
    service = ServoService(
        args.cell, robot, np.array(args.goal), config, connect=args.connect, listen=args.listen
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


def run_teach(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from teleview.ground.servo.perception import Descriptor, Recogniser, segments

    def fail(message: str) -> int:
        return command_error("servo teach", message)

    try:
        x, y = (int(v) for v in args.at.split(","))
    except ValueError:
        return fail(f"--at {args.at!r}: expected X,Y pixel coordinates")
    points = None
    if args.points:
        try:
            points = [[float(v) for v in p.split(",")] for p in args.points.split(";")]
        except ValueError:
            return fail(f"--points {args.points!r}: expected three X,Y,Z separated by ';'")
        if len(points) != 3 or any(len(p) != 3 for p in points):
            return fail("--points: three points of three coordinates")
    if not Path(args.image).is_file():
        return fail(f"{args.image} does not exist")
    image = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if image is None:
        return fail(f"{args.image} is not an image OpenCV can read")
    img = np.asarray(image, np.uint8)
    if not (0 <= x < img.shape[1] and 0 <= y < img.shape[0]):
        return fail(f"--at {x},{y} is outside the {img.shape[1]}x{img.shape[0]} image")
    mask = next((m for m in segments(img) if m[y, x]), None)
    if mask is None:
        return fail(f"no segment closed by edges contains {x},{y}")
    rec = Recogniser(Descriptor.of(img, mask), args.t_color, args.t_sigma)
    extra: dict[str, object] = {"pixels": int(mask.sum())}
    if points is not None:
        extra["desired_points"] = points
    try:
        rec.save(args.out, **extra)
    except OSError as exc:
        return fail(f"cannot write {args.out}: {exc.strerror or exc}")
    print(
        f"taught: intensity {rec.reference.intensity:.1f}, "
        f"sigma {[round(v, 2) for v in rec.reference.sigma]}, "
        f"{int(mask.sum())} px -> {args.out}"
    )
    return 0
