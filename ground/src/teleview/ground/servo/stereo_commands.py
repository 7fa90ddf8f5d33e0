"""The stereo camera's subcommands: ``stereo source`` (a stereo camera as a Zenoh service), ``stereo
snapshot`` (one pair of the simulated cell, for teaching) and ``stereo disparity`` (a pair's disparity)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from teleview.common.cli import Groups, add_network_arguments, command_error, size_argument
from teleview.ground.servo.cli_args import pose_argument
from teleview.ground.servo.optics import FOCAL_PX

if TYPE_CHECKING:
    from teleview.ground.servo.sim_cell import SimCell


def register(groups: Groups) -> None:
    _register_stereo_disparity(groups)
    _register_stereo_source(groups)
    _register_stereo_snapshot(groups)


def _register_stereo_disparity(groups: Groups) -> None:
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


def _register_stereo_source(groups: Groups) -> None:
    src = groups.command(
        "stereo",
        "source",
        "a stereo camera as a Zenoh service: side-by-side JPEG pairs on teleview/{c}/stereo/jpeg",
        run_stereo_source,
    )
    add_network_arguments(src)
    src.add_argument("--cell", default="cell1", help="cell id in the key expressions")
    src.add_argument(
        "--camera",
        default="sim",
        metavar="sim|v4l2:DEV[,DEV]",
        help="sim: the simulated cell on the simulated arm (its pose from the servo state); v4l2:DEV: one "
        "device giving both halves side by side, v4l2:LEFT,RIGHT: two devices",
    )
    src.add_argument("--delay", type=float, default=0.0, help="publish each pair this late, s (a dead time)")
    src.add_argument("--quality", type=int, default=90, help="JPEG quality, 1-100")
    src.add_argument("--fps", type=float, default=10.0, help="v4l2: frame rate asked of the device(s)")
    add_scene_arguments(src)


def _register_stereo_snapshot(groups: Groups) -> None:
    snap = groups.command(
        "stereo",
        "snapshot",
        "one side-by-side pair of the simulated cell with the TCP at a pose (to teach from)",
        run_stereo_snapshot,
    )
    snap.add_argument(
        "--pose",
        type=pose_argument,
        default="0.3,0.1,0.4,0,0,0",
        metavar="X,Y,Z,RX,RY,RZ",
        help="TCP pose: metres, degrees (default: the cell's goal, 400 mm below the target)",
    )
    snap.add_argument(
        "--out", required=True, metavar="PAIR.png", help="the side-by-side pair (PNG, lossless)"
    )
    add_scene_arguments(snap)


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--brightness", type=float, default=1.0, help="sim: the light, 1 = as taught")
    parser.add_argument("--baseline", type=float, default=0.03, help="sim: the baseline, m")
    parser.add_argument(
        "--size", type=size_argument, default="1280x960", help="sim: each camera's image, WIDTHxHEIGHT"
    )
    parser.add_argument(
        "--focal-px",
        type=float,
        default=FOCAL_PX,
        help=f"sim: focal length in pixels ({FOCAL_PX:.0f}: 6 mm lens, 3.75 µm pixels; 2x2 binned: "
        f"{FOCAL_PX / 2:.0f} at 640x480)",
    )


def _sim_cell(args: argparse.Namespace) -> SimCell:
    from teleview.ground.servo.sim_cell import SimCell

    return SimCell(
        size=args.size, focal_px=args.focal_px, baseline_m=args.baseline, brightness=args.brightness
    )


def run_stereo_source(args: argparse.Namespace) -> int:
    from teleview.common.cli import block_until, wait_for_signal
    from teleview.common.logs import setup_logging
    from teleview.ground.servo.camera.base import StereoCameraError, make_stereo_camera
    from teleview.ground.servo.stereo_source import StereoSource

    setup_logging(verbose=args.verbose)
    try:
        cell = _sim_cell(args) if args.camera == "sim" else None
        camera = make_stereo_camera(args.camera, sim_cell=cell, size=args.size, fps=args.fps)
    except (ValueError, StereoCameraError) as exc:
        return command_error("stereo source", f"--camera: {exc}")
    if args.delay < 0 or not 1 <= args.quality <= 100:
        return command_error("stereo source", "--delay must be >= 0 and --quality 1-100")
    stop = wait_for_signal()
    source = StereoSource(
        args.cell, camera, delay_s=args.delay, quality=args.quality, connect=args.connect, listen=args.listen
    )
    try:
        source.start()
    except StereoCameraError as exc:
        return command_error("stereo source", str(exc))
    try:
        block_until(stop)
    finally:
        source.close()
    return 0 if source.failure is None else 1


def run_stereo_snapshot(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from teleview.ground.servo.camera.base import side_by_side

    try:
        cell = _sim_cell(args)
    except ValueError as exc:
        return command_error("stereo snapshot", str(exc))
    left, right = cell.render(np.array(args.pose))
    try:
        if not cv2.imwrite(args.out, side_by_side(left, right)):
            return command_error(
                "stereo snapshot", f"cannot write {args.out} (an image name such as pair.png)"
            )
    except cv2.error as exc:
        return command_error("stereo snapshot", f"cannot write {args.out}: {exc}")
    print(f"pair {left.shape[1]}x{left.shape[0]} x2 -> {args.out}")
    return 0


def run_stereo_disparity(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from teleview.common.config import ConfigError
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
    except (StereoError, ConfigError) as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"cannot write {args.out}: {exc.strerror or exc}")
    valid = np.isfinite(disp)
    print(
        f"disparity {disp.shape[1]}x{disp.shape[0]}: {valid.mean() * 100:.1f} % valid, "
        f"median {float(np.nanmedian(disp)) if valid.any() else float('nan'):.2f} px -> {args.out}"
    )
    return 0
