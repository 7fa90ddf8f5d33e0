"""Arguments the servo commands share: poses, and the stereo pair's geometry."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from teleview.cell.optics import FOCAL_PX
from teleview.common.cli import config_default
from teleview.common.sections import ServoConfig

if TYPE_CHECKING:  # the heavy modules are imported when a command runs, not when the CLI is built
    import numpy as np
    from numpy.typing import NDArray

    from teleview.cell.stereo import Intrinsics, Rectifier


def pose_argument(text: str) -> tuple[float, ...]:
    """``x,y,z,rx,ry,rz`` in metres and degrees (rotation vector components), as given (the config
    file's spelling; :func:`teleview.cell.pose.ur_pose` makes the UR pose of it)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected six numbers x,y,z,rx,ry,rz, got {text!r}") from None
    if len(values) != 6:
        raise argparse.ArgumentTypeError(f"expected six numbers x,y,z,rx,ry,rz, got {len(values)}")
    return tuple(values)


def dead_time_argument(text: str) -> float | str:
    """``auto`` (each pose's measured age) or a fixed dead time in seconds."""
    if text == "auto":
        return text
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
        metavar="X,Y,Z,RX,RY,RZ",
        help="the (rectified) left camera's pose on the TCP (m, degrees; OpenCV axes, z along the view) "
        f"{config_default(ServoConfig(), 'camera_mount')}: the simulated cell's, 50 mm along the tool axis",
    )


def pair_geometry(
    args: argparse.Namespace, size: tuple[int, int], *, calib: str | None = None
) -> Intrinsics | Rectifier:
    """:class:`Rectifier` from ``calib`` (default ``--calib``), else the ideal pair; raises StereoError
    naming the problem."""
    from teleview.cell.stereo import Calibration, Intrinsics, Rectifier

    calib = calib or args.calib
    if calib:
        return Rectifier(Calibration.load(calib))
    return Intrinsics.ideal(size, focal_px=args.focal_px, baseline_m=args.baseline)


def mount_matrix(camera_mount: Sequence[float]) -> NDArray[np.float64]:
    from teleview.cell.pose import pose_matrix, ur_pose

    return pose_matrix(ur_pose(camera_mount))
