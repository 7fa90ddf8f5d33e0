"""``teleview calibrate fisheye``: views in, the lens into the rig file (through a temporary file and a
rename, checked as a rig first), the residuals as a table and, if asked, a picture."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from teleview.calibrate.fisheye import CalibrationError, FisheyeFit, calibrate_fisheye
from teleview.calibrate.views_io import (
    board_for,
    capture_meta,
    check_camera,
    detect,
    draw_residuals,
    require_found,
    view_files,
    write_rig,
)
from teleview.common.cli import UsageError
from teleview.common.rig import load_rig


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


def _write_rig(args: argparse.Namespace, fit: FisheyeFit) -> Path:
    lens = fit.lens

    def change(data: dict[str, Any]) -> None:
        data.setdefault("omni", {})[args.lens] = {
            "fx": round(lens.fx, 4), "fy": round(lens.fy, 4), "cx": round(lens.cx, 4),
            "cy": round(lens.cy, 4), "k": [round(k, 8) for k in lens.k], "width": lens.width,
            "height": lens.height, "max_fov_deg": round(2 * lens.max_theta_deg, 3),
        }  # fmt: skip

    dropped = f", dropped {len(fit.dropped)}" if fit.dropped else ""
    return write_rig(
        args,
        "fisheye",
        change,
        f"omni.{args.lens} rms {fit.rms_px:.3f} px over {len(fit.views)} views{dropped}",
    )


def calibrate_views(args: argparse.Namespace) -> int:
    views = Path(args.views)
    files = view_files(views)
    meta = capture_meta(views)
    check_camera(meta, views, ("omni.front", "omni.back"))
    board = board_for(args.board, meta, views)
    omni = load_rig(args.config).omni
    current = (omni.back or omni.front) if args.lens == "back" else omni.front
    size = (current.width, current.height)
    detections = detect(
        board, files, size, what=f"the rig's omni.{args.lens} lens", label="calibrate fisheye"
    )
    require_found(detections, board, files, views)
    try:
        fit = calibrate_fisheye(detections, size, max_theta_deg=current.max_fov_deg / 2)
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    print(_table(fit))
    if args.residuals:
        draw_residuals(Path(args.residuals), size, detections, fit.residuals)
    print(f"calibrate fisheye: omni.{args.lens} written to {_write_rig(args, fit)}")
    return 0
