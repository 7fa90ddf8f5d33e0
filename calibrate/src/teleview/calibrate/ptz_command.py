"""``teleview calibrate ptz``: views at several zoom steps in, each step's intrinsics and distortion and
the focal length's monotone fit over zoom into the rig file (``ptz.zoom_table``), with the principal
point's drift; the residuals as a table and, if asked, a picture."""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from teleview.calibrate.fitting import CalibrationError, Fitted
from teleview.calibrate.ptz import ZoomCalibration, calibrate_zoom, monotone_focal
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


def _zoom_steps(args: argparse.Namespace, views: Path, meta: dict[str, Any]) -> dict[float, list[Path]]:
    """The views of each zoom step: from ``capture.json``, or all at ``--zoom``."""
    files = view_files(views)
    if args.zoom is not None:
        return {float(args.zoom): files}
    if not meta.get("views"):
        raise UsageError(f"--views {views}: no capture.json saying each view's zoom; give --zoom MM")
    steps: dict[float, list[Path]] = defaultdict(list)
    for entry in meta["views"]:
        if "zoom_mm" not in entry or "file" not in entry:
            raise UsageError(f"{views / 'capture.json'}: a view without its file and zoom_mm: {entry}")
        steps[float(entry["zoom_mm"])].append(views / entry["file"])
    return dict(sorted(steps.items()))


def _table(fits: list[Fitted[ZoomCalibration]], focal: np.ndarray) -> str:
    rows = [f"{'view':<22} {'points':>6} {'rms px':>7}"]
    for fit in fits:
        rows += [f"{v.name:<22} {v.points:>6} {v.rms_px:>7.3f}" for v in fit.views]
        rows += [f"{name:<22} {'-':>6} dropped: {why}" for name, why in fit.dropped]
    rows.append(
        f"{'zoom mm':>8} {'fx':>10} {'fy':>10} {'fit fx':>10} {'cx':>8} {'cy':>8} {'rms px':>7}  distortion"
    )
    for fit, (fx, _) in zip(fits, focal, strict=True):
        z = fit.result
        rows.append(
            f"{z.zoom_mm:>8g} {z.k[0, 0]:>10.2f} {z.k[1, 1]:>10.2f} {fx:>10.2f} {z.k[0, 2]:>8.2f} "
            f"{z.k[1, 2]:>8.2f} {fit.rms_px:>7.3f}  {', '.join(f'{d:.5f}' for d in z.dist[:4])}"
        )
    cx = [f.result.k[0, 2] for f in fits]
    cy = [f.result.k[1, 2] for f in fits]
    rows.append(f"principal point drift over zoom: {np.ptp(cx):.2f} px across, {np.ptp(cy):.2f} px down")
    return "\n".join(rows)


def _write(args: argparse.Namespace, fits: list[Fitted[ZoomCalibration]], focal: np.ndarray) -> Path:
    def change(data: dict[str, Any]) -> None:
        data.setdefault("ptz", {})["zoom_table"] = [
            {"zoom_mm": f.result.zoom_mm, "fx": round(float(fx), 3), "fy": round(float(fy), 3),
             "cx": round(float(f.result.k[0, 2]), 3), "cy": round(float(f.result.k[1, 2]), 3),
             "dist": [round(float(d), 8) for d in f.result.dist[:5]]}
            for f, (fx, fy) in zip(fits, focal, strict=True)
        ]  # fmt: skip

    worst = max(f.rms_px for f in fits)
    views = sum(len(f.views) for f in fits)
    return write_rig(
        args, "ptz", change, f"{len(fits)} zoom steps, {views} views, rms at most {worst:.3f} px"
    )


def calibrate_ptz_views(args: argparse.Namespace) -> int:
    views = Path(args.views)
    view_files(views)
    meta = capture_meta(views)
    check_camera(meta, views, ("ptz",))
    board = board_for(args.board, meta, views)
    ptz = load_rig(args.config).ptz
    size = (ptz.width, ptz.height)
    fits, detections = [], []
    for zoom, files in _zoom_steps(args, views, meta).items():
        found = detect(board, files, size, what="the rig's PTZ", label=f"calibrate ptz: zoom {zoom:g} mm")
        require_found(found, board, files, views)
        try:
            fits.append(calibrate_zoom(found, size, zoom))
        except CalibrationError as exc:
            raise UsageError(str(exc)) from None
        detections += found
    if len(fits) == 1 and len(ptz.zoom_table) == 0:
        print("calibrate ptz: one zoom step: the focal length at other zooms stays the lens's nominal one")
    focal = monotone_focal([f.result for f in fits])
    print(_table(fits, focal))
    if args.residuals:
        residuals = {name: r for f in fits for name, r in f.residuals.items()}
        draw_residuals(Path(args.residuals), size, detections, residuals)
    if len(fits) == 1:
        raise UsageError("one zoom step cannot make the zoom table: capture two or more (--zooms)")
    print(f"calibrate ptz: ptz.zoom_table written to {_write(args, fits, focal)}")
    return 0
