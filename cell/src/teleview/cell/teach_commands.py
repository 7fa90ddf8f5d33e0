"""``teleview servo teach``: the teaching stage (seed eq. 2.1, 2.3): the target's colour descriptors and
its desired points, from a view of it in the desired pose, as the YAML ``teleview servo --teach`` reads."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from teleview.cell.cli_args import add_pair_arguments, pair_geometry, pose_argument
from teleview.common.cli import UsageError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray


def register_teach(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    t = sub.add_parser(
        "teach",
        help="the teaching stage: store the target's descriptors and desired points from a view",
        description="Store the reference colour intensity and distribution (seed eq. 2.1, 2.3) of the "
        "segment under --at in the left image and, from a stereo pair, the desired points (the three "
        "feature points of teleview.cell.features), as YAML for `teleview servo --teach`.",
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
    from teleview.cell.camera.base import split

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

    from teleview.cell.camera.base import StereoCameraError
    from teleview.cell.stereo import StereoError
    from teleview.cell.vision import teach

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
        raise UsageError(str(exc)) from None
    rec, mask, _ = taught[0]
    extra: dict[str, object] = {
        "pixels": int(mask.sum()),
        "image_size": [int(left0.shape[1]), int(left0.shape[0])],
    }
    if stereo:
        found = np.mean([p for _, _, p in taught if p is not None], axis=0)
        extra["desired_points"] = np.round(found, 7).tolist()
        if points is not None:
            raise UsageError("--points goes with a single image: a pair gives its own points")
    elif points is not None:
        extra["desired_points"] = points
    if args.tcp is not None:
        from teleview.cell.pose import ur_pose

        extra["desired_tcp"] = [round(float(v), 7) for v in ur_pose(args.tcp)]
    try:
        rec.save(args.out, **extra)
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(
        f"taught: intensity {rec.reference.intensity:.1f}, "
        f"sigma {[round(v, 2) for v in rec.reference.sigma]}, {int(mask.sum())} px"
        + (f", points from {len(taught)} pair(s)" if stereo else "")
        + f" -> {args.out}"
    )
    return 0
