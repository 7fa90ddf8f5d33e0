"""``teleview calibrate stereo``: views of a board from both cameras of the servo cell's pair in, the
pair's calibration out as the YAML that ``teleview servo --calib`` and ``teleview stereo disparity
--calib`` read (through a temporary file and a rename, loaded and rectified with first), the errors as a
table and, if asked, a picture. Also the simulated pair's views, where the truth is known
(:func:`capture_stereo`, for ``teleview calibrate capture --sim --camera stereo``).

Views come in pairs, ``left_NNN`` and ``right_NNN`` (PNG or JPEG), beside the ``capture.json`` that
names the board and the image size. The module is loaded for every ``teleview`` command line (it
registers the command), so OpenCV and the fit are imported where they are used."""

# ruff: noqa: PLC0415 - heavy imports inside each function, as in the *commands.py modules
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from teleview.common.cli import Groups, UsageError

if TYPE_CHECKING:
    import numpy as np

    from teleview.calibrate.stereo_pair import PairDetection, StereoFit
    from teleview.cell.stereo import Calibration
    from teleview.common.board import Board

#: What capture writes beside the views (as ``teleview calibrate capture`` names it).
CAPTURE_FILE = "capture.json"
#: A view's file name: which camera, the pair's number.
PAIR_FILE = re.compile(r"(left|right)_(\d+)\.(png|jpe?g)", re.IGNORECASE)


def register_stereo(groups: Groups) -> None:
    """``teleview calibrate stereo`` (the ``calibrate`` group made first, by ``capture``)."""
    s = groups.command(
        "calibrate",
        "stereo",
        "the servo cell's stereo pair (each camera's intrinsics, the right's pose in the left's) from "
        "board views, written as the calibration YAML that servo --calib and stereo disparity --calib read",
        run_calibrate_stereo,
    )
    s.add_argument(
        "--views",
        required=True,
        metavar="DIR",
        help="left_NNN and right_NNN views (PNG or JPEG), as capture --camera stereo writes them",
    )
    s.add_argument("--board", help="the board (default: the one capture.json names)")
    s.add_argument("--out", required=True, metavar="FILE", help="the stereo calibration YAML written")
    s.add_argument("--residuals", metavar="PNG", help="draw each pair's residuals over the left|right image")


def capture_stereo(
    out: Path, board_text: str, *, views: int, seed: int, noise: float, baseline_m: float
) -> None:
    """``views`` pairs of the board ``board_text`` rendered through the simulated cell's pair of
    ``baseline_m`` into ``out`` (made; it must be empty), and ``capture.json`` naming the board, the size
    and the pair's truth (as the calibration file has it, with ``baseline_m``)."""
    import cv2

    from teleview.calibrate.stereo_pair import cell_pair, render_stereo_views

    board = _parse_board(board_text)
    if not 0 < baseline_m <= 1:
        raise UsageError(f"--baseline must be within 0..1 m, got {baseline_m}")
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"--out {out} is not empty: views of two captures would mix")
    truth = cell_pair(baseline_m)
    out.mkdir(parents=True, exist_ok=True)
    for i, (left, right) in enumerate(render_stereo_views(truth, board, views, seed=seed, noise=noise)):
        cv2.imwrite(str(out / f"left_{i:03d}.png"), left.image)
        cv2.imwrite(str(out / f"right_{i:03d}.png"), right.image)
        print(f"calibrate capture: {i + 1}/{views} pairs", end="\r", flush=True)
    meta = {
        "board": board_text,
        "camera": "stereo",
        "size": list(truth.size),
        "truth": {**calibration_document(truth), "baseline_m": truth.baseline_m},
    }
    (out / CAPTURE_FILE).write_text(json.dumps(meta, indent=2))
    print(f"\ncalibrate capture: {views} pairs of {board_text} in {out}")


def calibration_document(cal: Calibration) -> dict[str, Any]:
    """``cal`` as the calibration file's keys (``CalibrationFile``): plain lists and floats."""

    def rows(m: np.ndarray, places: int) -> list[list[float]]:
        return [[round(float(v), places) for v in row] for row in m]

    return {
        "k1": rows(cal.k1, 4),
        "d1": [round(float(v), 8) for v in cal.d1],
        "k2": rows(cal.k2, 4),
        "d2": [round(float(v), 8) for v in cal.d2],
        "r": rows(cal.r, 10),
        "t": [round(float(v), 9) for v in cal.t],
        "size": list(cal.size),
    }


def _parse_board(text: str) -> Board:
    from teleview.common.board import Board, BoardError

    try:
        return Board.parse(text)
    except BoardError as exc:
        raise UsageError(f"--board: {exc}") from None


def _pair_files(views: Path) -> list[tuple[str, Path, Path]]:
    """Each pair's number and its left and right views, in order; every view must have its other half."""
    halves: dict[str, dict[str, Path]] = {}
    for path in sorted(views.iterdir()) if views.is_dir() else []:
        if found := PAIR_FILE.fullmatch(path.name):
            halves.setdefault(found[2], {})[found[1].lower()] = path
    if not halves:
        raise UsageError(f"--views {views}: no left_NNN/right_NNN views (PNG or JPEG) there")
    for number, pair in halves.items():
        for side, other in (("left", "right"), ("right", "left")):
            if other not in pair:
                raise UsageError(
                    f"{pair[side]} has no {other}_{number} beside it: each view needs its other half"
                )
    return [(n, halves[n]["left"], halves[n]["right"]) for n in sorted(halves, key=int)]


def _read_pair(left: Path, right: Path, size: tuple[int, int] | None, whose: str) -> list[np.ndarray]:
    """Both views, grey; :class:`UsageError` for a view that is no image, halves of different sizes, or
    a pair not of ``size`` (``whose``: where that size comes from)."""
    import cv2

    greys = []
    for path in (left, right):
        grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise UsageError(f"{path}: not an image OpenCV reads")
        greys.append(grey)
    sizes = [(g.shape[1], g.shape[0]) for g in greys]
    if sizes[0] != sizes[1]:
        raise UsageError(
            f"{left} is {sizes[0][0]}x{sizes[0][1]}, {right.name} {sizes[1][0]}x{sizes[1][1]}: "
            "the two halves of a pair must be the same size"
        )
    if size is not None and sizes[0] != size:
        raise UsageError(
            f"{left} and {right.name} are {sizes[0][0]}x{sizes[0][1]}, {whose} {size[0]}x{size[1]}: "
            "views of another camera mixed in?"
        )
    return greys


def _detections(
    board: Board, files: list[tuple[str, Path, Path]], size: tuple[int, int] | None, whose: str
) -> tuple[list[PairDetection], list[tuple[str, str]], tuple[int, int], int]:
    """The pairs with the board found in both views, those skipped (and why), the views' size, and how
    many pairs show the board in either view."""
    from teleview.calibrate.stereo_pair import pair_detection

    found, skipped, seen = [], [], 0
    for i, (number, left, right) in enumerate(files):
        greys = _read_pair(left, right, size, whose)
        if size is None:
            size, whose = (greys[0].shape[1], greys[0].shape[0]), f"the first pair's ({left.name})"
        detected = [board.detect(g) for g in greys]
        seen += any(d is not None for d in detected)
        pair = pair_detection(number, board, *detected)
        if isinstance(pair, str):
            skipped.append((number, pair))
        else:
            found.append(pair)
        print(
            f"calibrate stereo: board found in both views of {len(found)} of {i + 1} pairs",
            end="\r",
            flush=True,
        )
    print()
    assert size is not None  # there is at least one pair
    return found, skipped, size, seen


def _table(fit: StereoFit, skipped: list[tuple[str, str]]) -> str:
    rows = [f"{'view':<8} {'points':>6} {'rms px left':>11} {'right':>7}"]
    rows += [f"{v.name:<8} {v.points:>6} {v.rms_left_px:>11.3f} {v.rms_right_px:>7.3f}" for v in fit.views]
    rows += [f"{name:<8} {'-':>6} dropped: {why}" for name, why in fit.dropped]
    rows += [f"{name:<8} {'-':>6} skipped: {why}" for name, why in skipped]
    cal = fit.calibration
    for side, k, d in (("left", cal.k1, cal.d1), ("right", cal.k2, cal.d2)):
        rows.append(
            f"{side:<5} fx {k[0, 0]:.3f} fy {k[1, 1]:.3f} cx {k[0, 2]:.3f} cy {k[1, 2]:.3f} "
            f"d {', '.join(f'{v:.6f}' for v in d)}"
        )
    rows.append(
        f"baseline {cal.baseline_m * 1000:.3f} mm (t {', '.join(f'{v * 1000:.3f}' for v in cal.t)} mm); "
        f"rms {fit.rms_px:.3f} px over {len(fit.views)} pairs; "
        f"rectified rows rms {fit.rows_rms_px:.3f} px, max {fit.rows_max_px:.3f} px"
    )
    return "\n".join(rows)


def _draw_residuals(
    path: Path, fit: StereoFit, detections: list[PairDetection], size: tuple[int, int]
) -> None:
    """The left and right images side by side: each found corner a dot (red: a dropped pair's), its
    residual a line 50 times as long."""
    import cv2
    import numpy as np

    width, height = size
    canvas = np.full((height, 2 * width, 3), 255, np.uint8)
    for det in detections:
        kept = det.name in fit.residuals
        colour = (40, 40, 40) if kept else (0, 0, 220)
        residuals = fit.residuals.get(det.name, (np.zeros_like(det.left), np.zeros_like(det.right)))
        for offset, pixels, diffs in ((0, det.left, residuals[0]), (width, det.right, residuals[1])):
            for pixel, residual in zip(pixels, diffs, strict=True):
                start = (round(float(pixel[0])) + offset, round(float(pixel[1])))
                end = (
                    round(float(pixel[0] + 50 * residual[0])) + offset,
                    round(float(pixel[1] + 50 * residual[1])),
                )
                cv2.circle(canvas, start, 2, colour, -1)
                cv2.line(canvas, start, end, (200, 60, 0), 1)
    cv2.line(canvas, (width, 0), (width, height), (0, 0, 0), 2)
    for x, label in ((20, "left: residuals x50"), (width + 20, "right: residuals x50")):
        cv2.putText(canvas, label, (x, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (0, 0, 0), 2)
    if not cv2.imwrite(str(path), canvas):
        raise UsageError(f"--residuals {path}: cannot write it (a .png or .jpg where a folder exists?)")


def _write_calibration(out: Path, fit: StereoFit) -> None:
    """The calibration file with a comment saying when and how well; loaded and rectified with, then
    renamed over ``out``."""
    import yaml

    from teleview.cell.stereo import Calibration, Rectifier
    from teleview.common.config import ConfigError

    cal = fit.calibration
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    dropped = f", dropped {len(fit.dropped)}" if fit.dropped else ""
    header = (
        f"# teleview calibrate stereo, {when}: rms {fit.rms_px:.3f} px over {len(fit.views)} pairs{dropped};"
        f" baseline {cal.baseline_m * 1000:.3f} mm; rectified rows rms {fit.rows_rms_px:.3f} px,"
        f" max {fit.rows_max_px:.3f} px\n"
    )
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(
            header + yaml.safe_dump(calibration_document(cal), sort_keys=False, default_flow_style=None)
        )
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write it: {exc.strerror or exc}") from None
    try:
        Rectifier(Calibration.load(tmp))  # a calibration teleview reads and rectifies with, or nothing
    except ConfigError as exc:
        tmp.unlink()
        raise UsageError(f"the stereo calibration would not load: {exc}") from None
    os.replace(tmp, out)


def _capture_size(capture: dict[str, Any], views: Path) -> tuple[int, int] | None:
    if "size" not in capture:
        return None
    try:
        width, height = (int(v) for v in capture["size"])
    except (TypeError, ValueError):
        raise UsageError(f"{views / CAPTURE_FILE}: size {capture['size']!r} is not [width, height]") from None
    return width, height


def run_calibrate_stereo(args: argparse.Namespace) -> int:
    """``teleview calibrate stereo``: the views' pair fitted, its table printed, its file written."""
    from teleview.calibrate.fitting import CalibrationError
    from teleview.calibrate.stereo_pair import calibrate_stereo
    from teleview.calibrate.views_io import board_for, capture_meta

    views = Path(args.views)
    files = _pair_files(views)
    capture = capture_meta(views)
    board = board_for(args.board, capture, views)
    size = _capture_size(capture, views)
    found, skipped, size, seen = _detections(board, files, size, f"the capture's ({CAPTURE_FILE})")
    if not seen:
        raise UsageError(
            f"the board ({board.kind} {board.squares[0]}x{board.squares[1]}) is in none of the "
            f"{len(files)} pairs in {views}"
        )
    try:
        fit = calibrate_stereo(found, size)
    except CalibrationError as exc:
        print("\n".join(f"{name:<8} {'-':>6} skipped: {why}" for name, why in skipped))
        raise UsageError(str(exc)) from None
    print(_table(fit, skipped))
    if args.residuals:
        _draw_residuals(Path(args.residuals), fit, found, size)
    _write_calibration(Path(args.out), fit)
    print(f"calibrate stereo: the pair's calibration written to {args.out}")
    return 0
