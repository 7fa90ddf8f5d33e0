"""``teleview calibrate fisheye``: views in, the lens into the rig file (through a temporary file and a
rename, checked as a rig first), the residuals as a table and, if asked, a picture."""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path

import cv2
import numpy as np
import yaml

from teleview.common.cli import UsageError
from teleview.common.config import ConfigError
from teleview.common.rig import load_rig
from teleview.ground.calibrate.board import Board, BoardError
from teleview.ground.calibrate.fisheye import CalibrationError, Detection, FisheyeFit, calibrate_fisheye

IMAGES = (".png", ".jpg", ".jpeg")


def _board(args: argparse.Namespace, views: Path) -> Board:
    text = args.board
    meta = views / "capture.json"
    if text is None and meta.exists():
        text = json.loads(meta.read_text())["board"]
    if text is None:
        raise UsageError(f"--board: none given and no capture.json in {views}")
    try:
        return Board.parse(text)
    except BoardError as exc:
        raise UsageError(f"--board: {exc}") from None


def _detections(board: Board, files: list[Path], size: tuple[int, int]) -> list[Detection]:
    points, found = board.points(), []
    for i, path in enumerate(files):
        grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise UsageError(f"{path}: not an image OpenCV reads")
        if (grey.shape[1], grey.shape[0]) != size:
            raise UsageError(
                f"{path} is {grey.shape[1]}x{grey.shape[0]}, the rig's lens {size[0]}x{size[1]}: "
                "views of another camera, or a rig file that does not match them"
            )
        detected = board.detect(grey)
        if detected is not None:
            found.append(Detection(path.name, points[detected[0]], detected[1]))
        print(f"calibrate fisheye: board found in {len(found)} of {i + 1} views", end="\r", flush=True)
    print()
    return found


def _table(fit: FisheyeFit) -> str:
    rows = [f"{'view':<16} {'points':>6} {'rms px':>7}"]
    rows += [f"{v.name:<16} {v.points:>6} {v.rms_px:>7.3f}" for v in fit.views]
    rows += [f"{name:<16} {'-':>6} dropped: {why}" for name, why in fit.dropped]
    lens = fit.lens
    rows.append(
        f"fx {lens.fx:.3f} fy {lens.fy:.3f} cx {lens.cx:.3f} cy {lens.cy:.3f} "
        f"k {', '.join(f'{k:.6f}' for k in lens.k)}; rms {fit.rms_px:.3f} px over {len(fit.views)} views"
    )
    return "\n".join(rows)


def _draw_residuals(path: Path, fit: FisheyeFit, detections: list[Detection], size: tuple[int, int]) -> None:
    """Each found corner as a dot, its residual as a line 50 times as long."""
    canvas = np.full((size[1], size[0], 3), 255, np.uint8)
    kept = {v.name for v in fit.views}
    for det in detections:
        colour = (40, 40, 40) if det.name in kept else (0, 0, 220)
        for pixel, residual in zip(
            det.pixels, fit.residuals.get(det.name, np.zeros_like(det.pixels)), strict=True
        ):
            start = (round(float(pixel[0])), round(float(pixel[1])))
            end = (round(float(pixel[0] + 50 * residual[0])), round(float(pixel[1] + 50 * residual[1])))
            cv2.circle(canvas, start, 2, colour, -1)
            cv2.line(canvas, start, end, (200, 60, 0), 1)
    cv2.putText(canvas, "residuals x50", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (0, 0, 0), 2)
    cv2.imwrite(str(path), canvas)


def _write_rig(args: argparse.Namespace, fit: FisheyeFit) -> Path:
    """The rig file with the lens replaced, a comment saying when and how well; checked, then renamed."""
    source = Path(args.config) if args.config else None
    data = yaml.safe_load(source.read_text()) if source else {}
    lens = fit.lens
    omni = data.setdefault("omni", {})
    omni[args.lens] = {
        "fx": round(lens.fx, 4), "fy": round(lens.fy, 4), "cx": round(lens.cx, 4), "cy": round(lens.cy, 4),
        "k": [round(k, 8) for k in lens.k], "width": lens.width, "height": lens.height,
        "max_fov_deg": round(2 * lens.max_theta_deg, 3),
    }  # fmt: skip
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    dropped = f", dropped {len(fit.dropped)}" if fit.dropped else ""
    header = (
        f"# omni.{args.lens}: teleview calibrate fisheye, {when}: rms {fit.rms_px:.3f} px over "
        f"{len(fit.views)} views{dropped}\n"
    )
    out = Path(args.out)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(header + yaml.safe_dump(data, sort_keys=False))
    try:
        load_rig(tmp)  # a rig teleview reads, or nothing is replaced
    except ConfigError as exc:
        tmp.unlink()
        raise UsageError(f"the calibrated rig would not load: {exc}") from None
    os.replace(tmp, out)
    return out


def calibrate_views(args: argparse.Namespace) -> int:
    views = Path(args.views)
    files = sorted(p for p in views.glob("*") if p.suffix.lower() in IMAGES) if views.is_dir() else []
    if not files:
        raise UsageError(f"--views {views}: no PNG or JPEG views there")
    board = _board(args, views)
    omni = load_rig(args.config).omni
    current = (omni.back or omni.front) if args.lens == "back" else omni.front
    size = (current.width, current.height)
    detections = _detections(board, files, size)
    if not detections:
        raise UsageError(
            f"the board ({board.kind} {board.squares[0]}x{board.squares[1]}) is in none of the "
            f"{len(files)} views in {views}"
        )
    try:
        fit = calibrate_fisheye(detections, size, max_theta_deg=current.max_fov_deg / 2)
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    print(_table(fit))
    if args.residuals:
        _draw_residuals(Path(args.residuals), fit, detections, size)
    print(f"calibrate fisheye: omni.{args.lens} written to {_write_rig(args, fit)}")
    return 0
