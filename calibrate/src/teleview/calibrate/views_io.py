"""What every ``teleview calibrate`` command shares: the views in a folder and what ``capture`` wrote
beside them, the board found in each, the residuals drawn over the image, and the rig file written
through a temporary file and a rename, checked as a rig first."""

from __future__ import annotations

import argparse
import datetime
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from teleview.calibrate.fitting import Detection
from teleview.common.board import Board, BoardError
from teleview.common.cameras import F64
from teleview.common.cli import UsageError
from teleview.common.config import ConfigError
from teleview.common.rig import load_rig

IMAGES = (".png", ".jpg", ".jpeg")
#: What ``capture`` writes beside the views: the board, the camera, the image size, each view's zoom and
#: attitude (simulated: the truth too).
CAPTURE_FILE = "capture.json"


def capture_meta(views: Path) -> dict[str, Any]:
    """``capture.json`` of a views folder, or {} when there is none."""
    meta = views / CAPTURE_FILE
    if not meta.exists():
        return {}
    try:
        data = json.loads(meta.read_text())
    except json.JSONDecodeError as exc:
        raise UsageError(f"{meta}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise UsageError(f"{meta}: expected an object with board, camera, size")
    return data


def view_files(views: Path) -> list[Path]:
    files = sorted(p for p in views.glob("*") if p.suffix.lower() in IMAGES) if views.is_dir() else []
    if not files:
        raise UsageError(f"--views {views}: no PNG or JPEG views there")
    return files


def check_camera(meta: dict[str, Any], views: Path, wanted: Sequence[str]) -> None:
    """A usage error when ``capture.json`` says the views are of a camera other than ``wanted``."""
    camera = meta.get("camera")
    if camera is not None and camera not in wanted:
        raise UsageError(f"--views {views}: views of {camera} (capture.json), not of {' or '.join(wanted)}")


def board_for(text: str | None, meta: dict[str, Any], views: Path) -> Board:
    """``--board``, or the board ``capture.json`` names."""
    text = text or meta.get("board")
    if text is None:
        raise UsageError(f"--board: none given and no {CAPTURE_FILE} in {views}")
    try:
        return Board.parse(text)
    except BoardError as exc:
        raise UsageError(f"--board: {exc}") from None


def detect(
    board: Board, files: Sequence[Path], size: tuple[int, int], *, what: str, label: str
) -> list[Detection]:
    """The board's corners in each view that shows it; a usage error for a view that is not an image or
    not of ``size`` (``what`` names the camera). Progress on one line as ``label``."""
    points, found = board.points(), []
    for i, path in enumerate(files):
        grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise UsageError(f"{path}: not an image OpenCV reads")
        if (grey.shape[1], grey.shape[0]) != size:
            raise UsageError(
                f"{path} is {grey.shape[1]}x{grey.shape[0]}, {what} {size[0]}x{size[1]}: "
                "views of another camera, or a rig file that does not match them"
            )
        detected = board.detect(grey)
        if detected is not None:
            found.append(Detection(path.name, points[detected[0]], detected[1]))
        print(f"{label}: board found in {len(found)} of {i + 1} views", end="\r", flush=True)
    print()
    return found


def require_found(found: Sequence[Detection], board: Board, files: Sequence[Path], views: Path) -> None:
    if not found:
        raise UsageError(
            f"the board ({board.kind} {board.squares[0]}x{board.squares[1]}) is in none of the "
            f"{len(files)} views in {views}"
        )


def draw_residuals(
    path: Path, size: tuple[int, int], detections: Sequence[Detection], residuals: dict[str, F64]
) -> None:
    """Each found corner as a dot (red: its view was dropped), its residual as a line 50 times as long."""
    canvas = np.full((size[1], size[0], 3), 255, np.uint8)
    for det in detections:
        colour = (40, 40, 40) if det.name in residuals else (0, 0, 220)
        for pixel, residual in zip(
            det.pixels, residuals.get(det.name, np.zeros_like(det.pixels)), strict=True
        ):
            start = (round(float(pixel[0])), round(float(pixel[1])))
            end = (round(float(pixel[0] + 50 * residual[0])), round(float(pixel[1] + 50 * residual[1])))
            cv2.circle(canvas, start, 2, colour, -1)
            cv2.line(canvas, start, end, (200, 60, 0), 1)
    cv2.putText(canvas, "residuals x50", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (0, 0, 0), 2)
    if not cv2.imwrite(str(path), canvas):
        raise UsageError(f"--residuals {path}: cannot write it (a PNG name in a folder that exists)")


def write_rig(
    args: argparse.Namespace, command: str, change: Callable[[dict[str, Any]], None], summary: str
) -> Path:
    """``--config`` (or the built-in rig's defaults) with ``change`` made to its YAML, to ``--out``; a
    comment first says which ``command``, when, and ``summary`` (earlier calibrations' comments kept above
    it). Checked as a rig, then renamed into place."""
    source = Path(args.config) if args.config else None
    data = (yaml.safe_load(source.read_text()) or {}) if source else {}
    change(data)
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = f"# teleview calibrate {command}, {when}: {summary}\n"
    old = [
        line
        for line in (source.read_text().splitlines() if source else [])
        if line.startswith("# teleview calibrate ")
    ]
    out = Path(args.out)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text("".join(f"{line}\n" for line in old) + header + yaml.safe_dump(data, sort_keys=False))
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write it ({exc.strerror or exc})") from None
    try:
        load_rig(tmp)  # a rig teleview reads, or nothing is replaced
    except ConfigError as exc:
        tmp.unlink()
        raise UsageError(f"the calibrated rig would not load: {exc}") from None
    os.replace(tmp, out)
    return out
