"""``teleview calibrate``: calibration views from the simulated rig (``capture --sim``), and the omni
camera's fisheye intrinsics from views (``fisheye``), written into a rig file."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from teleview.common.cli import Groups, UsageError

GROUP = "calibrate"
GROUP_HELP = "calibrate the rig's cameras from views of a board"
#: What ``capture`` writes beside the views: the board, the camera, the image size (simulated: the truth).
CAPTURE_FILE = "capture.json"


def register(groups: Groups) -> None:
    c = groups.command(
        GROUP,
        "capture",
        "calibration views of a board: rendered from the simulated rig (--sim), where the truth is known",
        run_capture,
        group_help=GROUP_HELP,
    )
    c.add_argument(
        "--sim", action="store_true", required=True, help="render the views from the simulated rig"
    )
    c.add_argument("--lens", choices=("front", "back"), default="front", help="which omni lens")
    c.add_argument(
        "--board", default="charuco:9x6,0.04,0.03", help="charuco:AxB,SQUARE,MARKER or chessboard:AxB,SQUARE"
    )
    c.add_argument(
        "--views", type=int, default=30, help="how many board poses (20-40 make a good fisheye fit)"
    )
    c.add_argument("--noise", type=float, default=2.0, help="sensor noise, grey levels (1 sigma)")
    c.add_argument("--seed", type=int, default=0, help="the poses' random seed")
    c.add_argument(
        "--config", metavar="FILE", help="the rig whose lens is rendered (default: the built-in one)"
    )
    c.add_argument("--out", required=True, metavar="DIR", help="where the views go (made; must be empty)")
    f = groups.command(
        GROUP,
        "fisheye",
        "an omni lens's Kannala-Brandt intrinsics from board views, written into the rig file",
        run_fisheye,
    )
    f.add_argument(
        "--views", required=True, metavar="DIR", help="the views (PNG or JPEG), as capture writes them"
    )
    f.add_argument("--board", help="the board (default: the one capture.json names)")
    f.add_argument(
        "--lens", choices=("front", "back"), default="front", help="which omni lens the views are of"
    )
    f.add_argument("--config", metavar="FILE", help="the rig file to update (default: the built-in rig)")
    f.add_argument("--out", required=True, metavar="FILE", help="the rig file written (it may be --config)")
    f.add_argument("--residuals", metavar="PNG", help="draw each view's residuals over the image here")


def run_capture(args: argparse.Namespace) -> int:
    import cv2

    from teleview.common.rig import load_rig
    from teleview.ground.calibrate.board import Board, BoardError
    from teleview.ground.calibrate.synthetic import render_views

    if not 1 <= args.views <= 200:
        raise UsageError(f"--views must be within 1..200, got {args.views}")
    if args.noise < 0:
        raise UsageError(f"--noise must be 0 or more, got {args.noise}")
    try:
        board = Board.parse(args.board)
    except BoardError as exc:
        raise UsageError(f"--board: {exc}") from None
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"--out {out} is not empty: views of two captures would mix")
    omni = load_rig(args.config).omni
    lens = (omni.back or omni.front) if args.lens == "back" else omni.front
    model = lens.model()
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for i, view in enumerate(render_views(model, board, args.views, seed=args.seed, noise=args.noise)):
        name = f"view{i:03d}.png"
        cv2.imwrite(str(out / name), view.image)
        names.append(name)
        print(f"calibrate capture: {i + 1}/{args.views} views", end="\r", flush=True)
    truth = {"fx": model.fx, "fy": model.fy, "cx": model.cx, "cy": model.cy, "k": list(model.k)}
    meta = {
        "board": args.board,
        "camera": f"omni.{args.lens}",
        "size": [model.width, model.height],
        "truth": truth,
    }
    (out / CAPTURE_FILE).write_text(json.dumps(meta, indent=2))
    print(f"\ncalibrate capture: {len(names)} views of {args.board} in {out}")
    return 0


def run_fisheye(args: argparse.Namespace) -> int:
    from teleview.ground.calibrate.fisheye_command import calibrate_views

    return calibrate_views(args)
