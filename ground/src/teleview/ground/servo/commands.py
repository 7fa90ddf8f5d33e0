"""The servo component's subcommands: ``eval servo`` and ``stereo disparity``."""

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


def run_stereo_disparity(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from teleview.ground.servo.stereo import Calibration, Rectifier, StereoError, disparity

    def fail(message: str) -> int:
        print(f"teleview stereo disparity: error: {message}", file=sys.stderr)
        return 2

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
