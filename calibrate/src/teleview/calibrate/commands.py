"""``teleview calibrate``: calibration views from the simulated rig (``capture --sim``), and from views
the omni lenses' intrinsics (``fisheye``), the PTZ's over zoom (``ptz``) and the omni camera's rotation
and offset in the body (``extrinsics``), each written into a rig file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from teleview.calibrate.stereo_command import register_stereo
from teleview.common.cli import Groups, UsageError, add_network_arguments

if TYPE_CHECKING:
    from teleview.common.board import Board
    from teleview.common.rig import RigConfig

GROUP = "calibrate"
GROUP_HELP = "calibrate the rig's cameras from views of a board"
#: The boards ``capture`` draws unless told: the extrinsics' must show in the omni camera at a metre.
BOARDS = {"rig": "charuco:6x4,0.12,0.09"}
DEFAULT_BOARD = "charuco:9x6,0.04,0.03"
#: The zoom steps ``capture --camera ptz`` takes unless told, mm.
ZOOMS = "5,10,20,35,50"


def register(groups: Groups) -> None:
    _register_capture(groups)
    register_stereo(groups)
    _register_fisheye(groups)
    _register_ptz(groups)
    _register_extrinsics(groups)


def _common(p: argparse.ArgumentParser, camera: str) -> None:
    p.add_argument(
        "--views",
        required=True,
        metavar="DIR",
        help=f"the {camera} views (PNG or JPEG), as capture writes them",
    )
    p.add_argument("--board", help="the board (default: the one capture.json names)")
    p.add_argument("--config", metavar="FILE", help="the rig file to update (default: the built-in rig)")
    p.add_argument("--out", required=True, metavar="FILE", help="the rig file written (it may be --config)")
    p.add_argument("--residuals", metavar="PNG", help="draw each view's residuals over the image here")


def _register_capture(groups: Groups) -> None:
    c = groups.command(
        GROUP,
        "capture",
        "calibration views of a board: rendered from the simulated rig (--sim), where the truth is known",
        run_capture,
        group_help=GROUP_HELP,
    )
    c.add_argument(
        "--sim",
        action="store_true",
        help="render the views from the simulated rig (the truth beside them); without it: from the live "
        "cameras, as the ground receives them (--connect), saving the views that add what is missing",
    )
    c.add_argument(
        "--camera",
        choices=("omni", "ptz", "rig", "stereo"),
        default="omni",
        help="omni: one omni lens (for calibrate fisheye); ptz: the PTZ at each --zooms step (calibrate "
        "ptz); rig: placements seen by the PTZ and the omni camera at once (calibrate extrinsics); "
        "stereo: the servo cell's camera pair (calibrate stereo; live: the cell --id's stereo source)",
    )
    c.add_argument("--baseline", type=float, default=0.03, help="--camera stereo: the pair's baseline, m")
    c.add_argument("--lens", choices=("front", "back"), default="front", help="--camera omni: which lens")
    c.add_argument("--zooms", default=ZOOMS, metavar="MM,MM,...", help=f"--camera ptz: zoom steps ({ZOOMS})")
    c.add_argument(
        "--board",
        help=f"charuco:AxB,SQUARE,MARKER or chessboard:AxB,SQUARE (default {DEFAULT_BOARD}; --camera rig "
        f"{BOARDS['rig']}, large enough for the omni camera at a metre)",
    )
    c.add_argument(
        "--views",
        type=int,
        default=30,
        help="board poses (per zoom step for ptz, placements for rig); 20-40 make a good fit",
    )
    c.add_argument("--noise", type=float, default=2.0, help="sensor noise, grey levels (1 sigma)")
    c.add_argument("--seed", type=int, default=0, help="the poses' random seed")
    c.add_argument("--config", metavar="FILE", help="the rig rendered (the truth; default: the built-in one)")
    c.add_argument("--out", required=True, metavar="DIR", help="where the views go (made; must be empty)")
    live = c.add_argument_group("live capture (without --sim)")
    live.add_argument(
        "--tilt-deg",
        type=float,
        default=20.0,
        help="a board turned this far from facing the camera counts as tilted (the poses asked for)",
    )
    live.add_argument("--timeout", type=float, default=0.0, help="stop after this many seconds (0: never)")
    add_network_arguments(c)


def _register_fisheye(groups: Groups) -> None:
    f = groups.command(
        GROUP,
        "fisheye",
        "an omni lens's Kannala-Brandt intrinsics from board views, written into the rig file (the "
        "lens-to-lens rotation comes from calibrate extrinsics, which links both lenses through the PTZ)",
        run_fisheye,
    )
    _common(f, "omni lens's")
    f.add_argument(
        "--lens", choices=("front", "back"), default="front", help="which omni lens the views are of"
    )


def _register_ptz(groups: Groups) -> None:
    p = groups.command(
        GROUP,
        "ptz",
        "the PTZ's intrinsics and distortion at each zoom step and its focal length over zoom (monotone), "
        "written into the rig file as ptz.zoom_table",
        run_ptz,
    )
    _common(p, "PTZ")
    p.add_argument(
        "--zoom",
        type=float,
        metavar="MM",
        help="all views are at this zoom (default: each view's in capture.json)",
    )


def _register_extrinsics(groups: Groups) -> None:
    e = groups.command(
        GROUP,
        "extrinsics",
        "the omni camera's rotation and offset from the gimbal's zero and the back lens's tilt, from board "
        "placements seen by the PTZ (at known gimbal attitudes) and the omni camera; into the rig file",
        run_extrinsics,
    )
    _common(e, "placements'")
    e.add_argument(
        "--translation",
        choices=("board", "rig"),
        default="board",
        help="board: fit the omni's offset t_bo too; rig: keep the rig file's (the drawing's)",
    )


def _zooms(text: str) -> list[float]:
    try:
        zooms = [float(z) for z in text.split(",")]
    except ValueError:
        raise UsageError(f"--zooms {text!r}: expected millimetres such as 5,10,20") from None
    if sorted(set(zooms)) != zooms:
        raise UsageError(f"--zooms {text}: give each step once, in increasing order")
    return zooms


def _capture_board(args: argparse.Namespace) -> Board:
    from teleview.common.board import Board, BoardError

    if not 1 <= args.views <= 200:
        raise UsageError(f"--views must be within 1..200, got {args.views}")
    if args.noise < 0:
        raise UsageError(f"--noise must be 0 or more, got {args.noise}")
    try:
        return Board.parse(args.board or BOARDS.get(args.camera, DEFAULT_BOARD))
    except BoardError as exc:
        raise UsageError(f"--board: {exc}") from None


def _capture_zooms(args: argparse.Namespace, rig: RigConfig) -> list[float]:
    from teleview.common.cameras import ZoomOutOfRange

    zooms = _zooms(args.zooms) if args.camera == "ptz" else []
    for zoom in zooms:
        try:
            rig.ptz.model().check_focal(zoom)
        except ZoomOutOfRange as exc:
            raise UsageError(f"--zooms: {exc}") from None
    return zooms


def _capture_live(
    args: argparse.Namespace, rig: RigConfig, board: Board, out: Path, zooms: list[float]
) -> int:
    if not args.connect:
        raise UsageError("a live capture needs --connect ENDPOINT (the router, or the onboard service)")
    if args.tilt_deg <= 0 or args.timeout < 0:
        raise UsageError(
            f"--tilt-deg must be positive and --timeout 0 or more, got {args.tilt_deg}, {args.timeout}"
        )
    from teleview.calibrate.capture_live import capture_live

    out.mkdir(parents=True, exist_ok=True)
    return capture_live(args, rig, board, out, zooms)


def run_capture(args: argparse.Namespace) -> int:
    from teleview.calibrate import capture_sim
    from teleview.common.rig import rig_for_command

    board = _capture_board(args)
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"--out {out} is not empty: views of two captures would mix")
    rig = rig_for_command(args)
    zooms = _capture_zooms(args, rig)
    if not args.sim:
        return _capture_live(args, rig, board, out, zooms)
    out.mkdir(parents=True, exist_ok=True)
    common = {"views": args.views, "seed": args.seed, "noise": args.noise}
    if args.camera == "stereo":
        if not 0 < args.baseline <= 1:
            raise UsageError(f"--baseline must be within 0..1 m, got {args.baseline}")
        from teleview.calibrate.stereo_command import capture_stereo

        capture_stereo(out, board.text, baseline_m=args.baseline, **common)
    elif args.camera == "omni":
        capture_sim.capture_omni(out, rig, board, lens=args.lens, **common)
    elif args.camera == "ptz":
        capture_sim.capture_ptz(out, rig, board, zooms=zooms, **common)
    else:
        capture_sim.capture_rig(out, rig, board, **common)
    print(f"calibrate capture: views of {board.text} in {out}")
    return 0


def run_fisheye(args: argparse.Namespace) -> int:
    from teleview.calibrate.fisheye_command import calibrate_views

    return calibrate_views(args)


def run_ptz(args: argparse.Namespace) -> int:
    from teleview.calibrate.ptz_command import calibrate_ptz_views

    return calibrate_ptz_views(args)


def run_extrinsics(args: argparse.Namespace) -> int:
    from teleview.calibrate.extrinsics_command import calibrate_extrinsics_views

    return calibrate_extrinsics_views(args)
