"""``teleview calibrate extrinsics``: board placements seen by the PTZ and the omni camera in, the omni's
rotation and offset in the body (the gimbal's zero) and the back lens's tilt into the rig file; the
residuals as a table and, if asked, a picture."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from teleview.calibrate.capture_sim import ptz_camera
from teleview.calibrate.extrinsics import Extrinsics, Placement, calibrate_extrinsics
from teleview.calibrate.fitting import CalibrationError, Fitted
from teleview.calibrate.views_io import (
    board_for,
    capture_meta,
    check_camera,
    detect,
    draw_residuals,
    require_found,
    write_rig,
)
from teleview.common.board import Board
from teleview.common.cameras import F64
from teleview.common.cli import UsageError
from teleview.common.geometry import (
    R_BODY_OPTICAL,
    euler_from_quat,
    matrix_to_quat,
    quat_from_euler,
    quat_to_matrix,
)
from teleview.common.rig import RigConfig, load_rig


def _entries(views: Path, meta: dict[str, Any]) -> list[tuple[Path, Path, F64, float]]:
    """Each placement's PTZ view, omni view, the PTZ's optical frame in the body, and the zoom."""
    entries = meta.get("views") or []
    if not entries:
        raise UsageError(f"--views {views}: no capture.json listing each placement's views and attitude")
    out = []
    for entry in entries:
        try:
            yaw, pitch, roll = (math.radians(a) for a in entry["attitude_deg"])
            r_bp = quat_to_matrix(quat_from_euler(yaw, pitch, roll)) @ R_BODY_OPTICAL
            out.append((views / entry["ptz"], views / entry["omni"], r_bp, float(entry["zoom_mm"])))
        except (KeyError, TypeError, ValueError):
            raise UsageError(
                f"{views / 'capture.json'}: a placement without ptz, omni, zoom_mm and attitude_deg: {entry}"
            ) from None
    return out


def _placements(views: Path, meta: dict[str, Any], board: Board, rig: RigConfig) -> list[Placement]:
    """The placements whose board both cameras found (the others named and left out)."""
    entries = _entries(views, meta)
    omni = rig.omni.camera()
    label = "calibrate extrinsics"
    ptz_files, omni_files = [e[0] for e in entries], [e[1] for e in entries]
    in_ptz = {d.name: d for d in detect(board, ptz_files, (rig.ptz.width, rig.ptz.height),
                                        what="the rig's PTZ", label=f"{label}: PTZ")}  # fmt: skip
    require_found(list(in_ptz.values()), board, ptz_files, views)
    in_omni = {d.name: d for d in detect(board, omni_files, (omni.width, omni.height),
                                         what="the rig's omni camera", label=f"{label}: omni")}  # fmt: skip
    require_found(list(in_omni.values()), board, omni_files, views)
    placements = []
    for ptz_file, omni_file, r_bp, zoom in entries:
        if ptz_file.name not in in_ptz or omni_file.name not in in_omni:
            print(f"{label}: {ptz_file.stem}: the board is not in both views; left out")
            continue
        camera = ptz_camera(rig, zoom)
        placements.append(
            Placement(
                ptz_file.stem, r_bp, camera.k, camera.dist, in_ptz[ptz_file.name], in_omni[omni_file.name]
            )
        )
    return placements


def _ypr(r_bo: np.ndarray) -> tuple[float, float, float]:
    yaw, pitch, roll = (math.degrees(a) for a in euler_from_quat(matrix_to_quat(r_bo @ R_BODY_OPTICAL.T)))
    return yaw, pitch, roll


def _table(fit: Fitted[Extrinsics]) -> str:
    rows = [f"{'placement':<16} {'points':>6} {'rms px':>7}"]
    rows += [f"{v.name:<16} {v.points:>6} {v.rms_px:>7.3f}" for v in fit.views]
    rows += [f"{name:<16} {'-':>6} dropped: {why}" for name, why in fit.dropped]
    e = fit.result
    yaw, pitch, roll = _ypr(e.r_bo)
    rows.append(
        f"omni in the body (from the gimbal's zero): yaw {yaw:.4f}° pitch {pitch:.4f}° roll {roll:.4f}°"
    )
    rows.append(f"omni offset t_bo {', '.join(f'{1000 * t:.1f}' for t in e.t_bo)} mm (FRD)")
    rows.append(f"back lens tilt {', '.join(f'{a:.4f}' for a in e.back_tilt_deg)}° (rotation vector)")
    rows.append(
        f"rms: PTZ {e.ptz_rms_px:.3f} px, omni {e.omni_rms_px:.3f} px over {len(fit.views)} placements"
    )
    return "\n".join(rows)


def _write(args: argparse.Namespace, fit: Fitted[Extrinsics]) -> Path:
    e = fit.result

    def change(data: dict[str, Any]) -> None:
        omni = data.setdefault("omni", {})
        omni["ypr_deg"] = [round(a, 5) for a in _ypr(e.r_bo)]
        omni["t_bo_m"] = [round(float(t), 5) for t in e.t_bo]
        omni["back_tilt_deg"] = [round(a, 5) for a in e.back_tilt_deg]

    summary = (
        f"omni ypr, t_bo, back tilt; rms PTZ {e.ptz_rms_px:.3f} px, omni {e.omni_rms_px:.3f} px over "
        f"{len(fit.views)} placements"
    )
    return write_rig(args, "extrinsics", change, summary)


def calibrate_extrinsics_views(args: argparse.Namespace) -> int:
    views = Path(args.views)
    meta = capture_meta(views)
    check_camera(meta, views, ("rig",))
    board = board_for(args.board, meta, views)
    rig = load_rig(args.config)
    placements = _placements(views, meta, board, rig)
    try:
        fit = calibrate_extrinsics(
            placements,
            rig.omni.camera(),
            r_bo=rig.omni.r_bo(),
            t_bo=rig.omni.t_bo(),
            fix_translation=args.translation == "rig",
        )
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    print(_table(fit))
    if args.residuals:
        omni = rig.omni.camera()
        detections = [p.omni for p in placements]
        residuals = {
            p.omni.name: fit.residuals[p.name][len(p.ptz.pixels) :]
            for p in placements
            if p.name in fit.residuals
        }
        draw_residuals(Path(args.residuals), (omni.width, omni.height), detections, residuals)
    print(f"calibrate extrinsics: omni.ypr_deg, t_bo_m, back_tilt_deg written to {_write(args, fit)}")
    return 0
