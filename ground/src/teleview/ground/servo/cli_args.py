"""Arguments the servo commands share: poses, and the stereo pair's geometry."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from teleview.ground.servo.optics import FOCAL_PX

if TYPE_CHECKING:  # the heavy modules are imported when a command runs, not when the CLI is built
    import numpy as np
    from numpy.typing import NDArray

    from teleview.ground.servo.stereo import Intrinsics, Rectifier


def pose_argument(text: str) -> tuple[float, ...]:
    """``x,y,z,rx,ry,rz`` in metres and degrees (rotation vector components), as a UR pose (radians)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected six numbers x,y,z,rx,ry,rz, got {text!r}") from None
    if len(values) != 6:
        raise argparse.ArgumentTypeError(f"expected six numbers x,y,z,rx,ry,rz, got {len(values)}")
    return (*values[:3], *(math.radians(v) for v in values[3:]))


def dead_time_argument(text: str) -> float | None:
    """``auto`` (None: each pose's measured age) or a fixed dead time in seconds."""
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto or seconds, got {text!r}") from None
    if not 0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f"a dead time cannot be {value} s")
    return value


def add_pair_arguments(parser: argparse.ArgumentParser) -> None:
    """The stereo pair's geometry: a calibration, or an ideal rectified pair."""
    parser.add_argument(
        "--calib",
        metavar="FILE",
        help="calibration YAML (k1, d1, k2, d2, r, t, size); none: a rectified pair",
    )
    parser.add_argument("--baseline", type=float, default=0.03, help="without --calib: the baseline, m")
    parser.add_argument(
        "--focal-px",
        type=float,
        default=FOCAL_PX,
        help=f"without --calib: focal length in pixels ({FOCAL_PX:.0f}: 6 mm lens, 3.75 µm pixels)",
    )


def add_mount_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--camera-mount",
        type=pose_argument,
        default="0,0,0.05,0,0,0",
        metavar="X,Y,Z,RX,RY,RZ",
        help="the (rectified) left camera's pose on the TCP (m, degrees; OpenCV axes, z along the view); "
        "the default is the simulated cell's, 50 mm along the tool axis",
    )


def pair_geometry(args: argparse.Namespace, size: tuple[int, int]) -> Intrinsics | Rectifier:
    """:class:`Rectifier` from ``--calib``, else the ideal pair; raises StereoError naming the problem."""
    from teleview.ground.servo.stereo import Calibration, Intrinsics, Rectifier

    if args.calib:
        return Rectifier(Calibration.load(args.calib))
    return Intrinsics.ideal(size, focal_px=args.focal_px, baseline_m=args.baseline)


def mount_matrix(args: argparse.Namespace) -> NDArray[np.float64]:
    import numpy as np

    from teleview.ground.servo.pose import pose_matrix

    return pose_matrix(np.array(args.camera_mount))
