"""The stereo camera's subcommands: ``stereo source`` (a stereo camera as a Zenoh service), ``stereo
snapshot`` (one pair of the simulated cell, for teaching), ``stereo disparity`` (a pair's disparity) and
``bench stereo`` (its methods against a real pair's ground truth)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from teleview.cell.cli_args import pose_argument
from teleview.cell.optics import FOCAL_PX
from teleview.common.cell_devices import stereo_camera_flag
from teleview.common.cli import (
    Groups,
    UsageError,
    add_config_argument,
    add_network_arguments,
    config_default,
    device_flag,
    size_argument,
)
from teleview.common.sections import StereoSourceConfig

if TYPE_CHECKING:
    from collections.abc import Callable

    from teleview.cell.sim_cell import SimCell
    from teleview.cell.stereo import F32
    from teleview.cell.stereo_match import U8


SEED_RANGES = ("0:128", "64:192")
SEED_BLOCK = 15
MAX_DISPARITY = 128  # sgbm, bm: the search's default, seed 001's first range


def register(groups: Groups) -> None:
    _register_stereo_disparity(groups)
    _register_bench_stereo(groups)
    _register_stereo_source(groups)
    _register_stereo_snapshot(groups)


def _register_stereo_disparity(groups: Groups) -> None:
    d = groups.command(
        "stereo",
        "disparity",
        "disparity of a rectified (or, with --calib, rectifiable) stereo pair, as float32 pixels in a .npy",
        run_stereo_disparity,
        group_help="stereo tools for the servo camera pair",
    )
    d.add_argument("left", metavar="LEFT", help="left image")
    d.add_argument("right", metavar="RIGHT", help="right image")
    d.add_argument(
        "--out", required=True, metavar="DISP.npy", help="disparity, float32 pixels, NaN for holes"
    )
    d.add_argument(
        "--calib", metavar="FILE", help="calibration YAML (k1, d1, k2, d2, r, t, size); none: rectified"
    )
    d.add_argument(
        "--method",
        choices=("sgbm", "bm", "seed"),
        help="sgbm: OpenCV's semi-global matcher; bm: its block matcher; both to 1/16 px, matching the "
        "pair both ways and making holes where the two views disagree by more than 1 px. seed: the "
        "servo's block matching over --ranges combined (seed 001, eq. 3.13). Default: sgbm, the fewest "
        "bad pixels on Middlebury's Motorcycle pair (teleview bench stereo); seed when only --ranges is "
        "given",
    )
    d.add_argument(
        "--fill",
        action=argparse.BooleanOptionalAction,
        help="fill holes from the farther of the nearest valid neighbours on the row (occlusions show "
        "background), or --no-fill to leave them NaN (default: fill for sgbm and bm, not for seed)",
    )
    d.add_argument(
        "--max-disparity",
        type=int,
        metavar="N",
        help=f"sgbm, bm: search 0..N-1 px, N a multiple of 16 (default {MAX_DISPARITY})",
    )
    d.add_argument(
        "--ranges",
        nargs="+",
        metavar="MIN:COUNT",
        help="seed: disparity search ranges, the first preferred (COUNT a multiple of 16; default 0:128 "
        "64:192)",
    )
    d.add_argument(
        "--block",
        type=int,
        metavar="PX",
        help="block size, odd: sgbm 1..21 (default 5), bm 5..255 (default 9), seed >= 5 (default 15)",
    )


def _register_bench_stereo(groups: Groups) -> None:
    b = groups.command(
        "bench",
        "stereo",
        "stereo disparity's methods and OpenCV's matchers on a real pair with ground truth: bad pixels "
        "(> 2 px off or none), holes, time",
        run_bench_stereo,
    )
    b.add_argument("--repeat", type=int, default=3, help="runs of each method, the median timed")


def _register_stereo_source(groups: Groups) -> None:
    src = groups.command(
        "stereo",
        "source",
        "a stereo camera as a Zenoh service: side-by-side JPEG pairs on teleview/{c}/stereo/jpeg",
        run_stereo_source,
    )
    add_config_argument(src, "stereo_source")
    add_network_arguments(src, serves="cell")
    section = StereoSourceConfig()
    src.add_argument(
        "--camera",
        type=device_flag(stereo_camera_flag),
        metavar="sim|v4l2:DEV[,DEV]",
        help="sim: the simulated cell on the simulated arm (its pose from the servo state); v4l2:DEV: one "
        "device giving both halves side by side, v4l2:LEFT,RIGHT: two devices "
        f"{config_default(section, 'camera')}",
    )
    src.add_argument(
        "--vision-delay",
        type=float,
        metavar="S",
        help="the vision dead time: publish each pair S seconds after its capture "
        f"{config_default(section, 'vision_delay')}",
    )
    src.add_argument("--quality", type=int, help=f"JPEG quality, 1-100 {config_default(section, 'quality')}")
    src.add_argument(
        "--fps", type=float, help="v4l2: frame rate asked of the device(s) (default: the config's)"
    )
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
    from teleview.cell.sim_cell import SimCell

    return SimCell(
        size=args.size, focal_px=args.focal_px, baseline_m=args.baseline, brightness=args.brightness
    )


def run_stereo_source(args: argparse.Namespace) -> int:
    import msgspec

    from teleview.cell.camera.base import StereoCameraError
    from teleview.cell.camera.factory import make_stereo_camera
    from teleview.cell.stereo_source import StereoSource
    from teleview.common.cell_devices import SimStereoConfig, V4l2StereoConfig
    from teleview.common.cli import block_until, network, wait_for_signal
    from teleview.common.logs import setup_logging
    from teleview.common.rig import rig_for_command

    setup_logging(verbose=args.verbose)
    source_config = rig_for_command(args, "stereo_source").stereo_source
    camera_config = source_config.camera
    if args.fps is not None and isinstance(camera_config, V4l2StereoConfig):
        if not 0 < args.fps <= 240:
            raise UsageError(f"--fps must be within 0..240, got {args.fps}")
        camera_config = msgspec.structs.replace(camera_config, fps=args.fps)
    try:
        cell = _sim_cell(args) if isinstance(camera_config, SimStereoConfig) else None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    camera = make_stereo_camera(camera_config, sim_cell=cell)
    stop = wait_for_signal()
    source = StereoSource(source_config, camera, **network(args))
    try:
        source.start()
    except StereoCameraError as exc:
        raise UsageError(str(exc)) from None
    try:
        block_until(stop)
    finally:
        source.close()
    return 0


def run_stereo_snapshot(args: argparse.Namespace) -> int:
    import cv2

    from teleview.cell.camera.base import side_by_side
    from teleview.cell.pose import ur_pose

    try:
        cell = _sim_cell(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    left, right = cell.render(ur_pose(args.pose))
    try:
        if not cv2.imwrite(args.out, side_by_side(left, right)):
            raise UsageError(f"cannot write {args.out} (an image name such as pair.png)")
    except cv2.error as exc:
        raise UsageError(f"cannot write {args.out}: {exc}") from None
    print(f"pair {left.shape[1]}x{left.shape[0]} x2 -> {args.out}")
    return 0


def run_bench_stereo(args: argparse.Namespace) -> int:
    from teleview.cell.bench_stereo import bench

    if args.repeat < 1:
        raise UsageError(f"--repeat must be at least 1, got {args.repeat}")
    print(bench(args.repeat))
    return 0


def _method(args: argparse.Namespace) -> str:
    """The method asked for; given only --ranges, seed 001's (the flag is seed 001's alone)."""
    method: str = args.method or ("seed" if args.ranges else "sgbm")
    if method == "seed" and args.max_disparity is not None:
        raise UsageError("--max-disparity is for --method sgbm or bm; seed searches --ranges")
    if method != "seed" and args.ranges:
        raise UsageError(f"--ranges is for --method seed; {method} searches 0..N-1 with --max-disparity N")
    return method


def _seed_ranges(args: argparse.Namespace) -> tuple[tuple[int, int], ...]:
    texts = args.ranges or SEED_RANGES
    try:
        return tuple((int(lo), int(n)) for lo, n in (r.split(":") for r in texts))
    except ValueError:
        raise UsageError(f"--ranges {' '.join(texts)}: expected MIN:COUNT pairs such as 0:128") from None


def _matcher(args: argparse.Namespace, method: str) -> Callable[[U8, U8], F32]:
    """What turns the rectified pair into its disparity, with the flags checked."""
    from teleview.cell.stereo import disparity
    from teleview.cell.stereo_match import BLOCK_LIMITS, DEFAULT_BLOCK, Matcher, fill_holes

    if method == "seed":
        ranges, block = _seed_ranges(args), SEED_BLOCK if args.block is None else args.block

        def seed(left: U8, right: U8) -> F32:
            disp = disparity(left, right, ranges=ranges, block=block)
            return fill_holes(disp) if args.fill else disp

        return seed
    max_disparity = MAX_DISPARITY if args.max_disparity is None else args.max_disparity
    if max_disparity <= 0 or max_disparity % 16:
        raise UsageError(f"--max-disparity {max_disparity}: must be a positive multiple of 16")
    block = DEFAULT_BLOCK[method] if args.block is None else args.block
    lo, hi = BLOCK_LIMITS[method]
    if block % 2 == 0 or not lo <= block <= hi:
        raise UsageError(f"--block {block}: {method} needs an odd block size within {lo}..{hi}")
    return Matcher(method, max_disparity, block, fill=args.fill is not False)


def _read_grey(path: str) -> U8:
    import cv2
    import numpy as np

    if not Path(path).is_file():
        raise UsageError(f"{path} does not exist")
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise UsageError(f"{path} is not an image OpenCV can read")
    return np.asarray(img, np.uint8)


def run_stereo_disparity(args: argparse.Namespace) -> int:
    import numpy as np

    from teleview.cell.stereo import Calibration, Rectifier, StereoError
    from teleview.common.config import ConfigError

    method = _method(args)
    match = _matcher(args, method)
    left, right = _read_grey(args.left), _read_grey(args.right)
    try:
        if args.calib:
            left, right = Rectifier(Calibration.load(args.calib))(left, right)
        disp = match(left, right)
        np.save(args.out, disp)
    except (StereoError, ConfigError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    valid = np.isfinite(disp)
    print(
        f"disparity {disp.shape[1]}x{disp.shape[0]} ({method}): {valid.mean() * 100:.1f} % valid, "
        f"median {float(np.nanmedian(disp)) if valid.any() else float('nan'):.2f} px -> {args.out}"
    )
    return 0
