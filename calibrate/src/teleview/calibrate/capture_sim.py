"""Calibration views rendered from a simulated rig, the truth written beside them (``capture.json``):
an omni lens's, the PTZ's at several zoom steps, and board placements seen by the PTZ and the omni
camera at once with the gimbal's attitude (for the extrinsics)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from teleview.calibrate.synthetic import Pinhole, Renderer, render_views
from teleview.calibrate.views_io import CAPTURE_FILE
from teleview.common.board import Board
from teleview.common.cameras import F64
from teleview.common.geometry import (
    R_BODY_OPTICAL,
    euler_from_quat,
    matrix_to_quat,
    quat_from_euler,
    quat_to_matrix,
)
from teleview.common.rig import RigConfig

#: The zoom the extrinsics' views are taken at: the widest, where the board shows whole at arm's length.
EXTRINSICS_ZOOM_MM = 5.0


def _progress(label: str, done: int, total: int) -> None:
    print(f"calibrate capture: {label} {done}/{total}", end="\r", flush=True)


def _write(out: Path, name: str, image: np.ndarray) -> str:
    if not cv2.imwrite(str(out / name), image):
        raise OSError(f"cannot write {out / name}")
    return name


def _finish(out: Path, board: Board, meta: dict[str, Any]) -> None:
    (out / CAPTURE_FILE).write_text(json.dumps({"board": board.text, **meta}, indent=2))
    print()


def capture_omni(
    out: Path, rig: RigConfig, board: Board, *, lens: str, views: int, seed: int, noise: float
) -> None:
    omni = rig.omni
    model = ((omni.back or omni.front) if lens == "back" else omni.front).model()
    names = []
    for i, view in enumerate(render_views(model, board, views, seed=seed, noise=noise)):
        names.append(_write(out, f"view{i:03d}.png", view.image))
        _progress("views", i + 1, views)
    truth = {"fx": model.fx, "fy": model.fy, "cx": model.cx, "cy": model.cy, "k": list(model.k)}
    _finish(out, board, {"camera": f"omni.{lens}", "size": [model.width, model.height], "truth": truth,
                  "views": [{"file": n} for n in names]})  # fmt: skip


def ptz_camera(rig: RigConfig, zoom_mm: float) -> Pinhole:
    model = rig.ptz.model()
    dist = next((np.array(s.dist) for s in rig.ptz.zoom_table if s.zoom_mm == zoom_mm), np.zeros(5))
    return Pinhole(model.intrinsics(zoom_mm), dist, model.width, model.height)


def capture_ptz(
    out: Path, rig: RigConfig, board: Board, *, zooms: Sequence[float], views: int, seed: int, noise: float
) -> None:
    """``views`` views at each zoom step; each view's zoom in ``capture.json``."""
    entries, truth = [], {}
    for step, zoom in enumerate(zooms):
        camera = ptz_camera(rig, zoom)
        for i, view in enumerate(render_views(camera, board, views, seed=seed + step, noise=noise)):
            entries.append({"file": _write(out, f"ptz_z{zoom:g}_{i:03d}.png", view.image), "zoom_mm": zoom})
            _progress(f"zoom {zoom:g} mm views", i + 1, views)
        k = camera.k
        truth[f"{zoom:g}"] = {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}
    _finish(
        out,
        board,
        {"camera": "ptz", "size": [rig.ptz.width, rig.ptz.height], "truth": truth, "views": entries},
    )


def _placement(board: Board, rng: np.random.Generator, back: bool) -> tuple[F64, F64]:
    """A board pose in the body (FRD), 0.8-1.2 m away, ahead or behind, facing the rig (tilted)."""
    yaw = rng.uniform(-50, 50) + (180 if back else 0)
    pitch = rng.uniform(-35, 20)
    r_view = quat_to_matrix(quat_from_euler(math.radians(yaw), math.radians(pitch))) @ R_BODY_OPTICAL
    tilt, _ = cv2.Rodrigues(np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.4, 0.4)]))
    rotation = r_view @ tilt  # board axes in the body: z away from the rig
    width, height = (n * board.square_m for n in board.squares)
    centre = r_view[:, 2] * rng.uniform(0.8, 1.2)
    return rotation, centre - rotation @ np.array([width / 2, height / 2, 0.0])


def capture_rig(out: Path, rig: RigConfig, board: Board, *, views: int, seed: int, noise: float) -> None:
    """``views`` board placements around the rig (a third behind, for the back lens), each seen by the
    omni camera and by the PTZ with the gimbal turned to it; the attitude beside each pair."""
    rng = np.random.default_rng(seed)
    omni, ptz = Renderer(rig.omni.camera(), board), Renderer(ptz_camera(rig, EXTRINSICS_ZOOM_MM), board)
    r_bo, t_bo = rig.omni.r_bo(), rig.omni.t_bo()
    entries = []
    for i in range(views):
        r_b, t_b = _placement(board, rng, back=i % 3 == 2)
        aim = t_b + r_b @ np.array([*(n * board.square_m / 2 for n in board.squares), 0.0])
        yaw = math.degrees(math.atan2(aim[1], aim[0])) + rng.uniform(-3, 3)
        pitch = math.degrees(-math.atan2(aim[2], math.hypot(aim[0], aim[1]))) + rng.uniform(-3, 3)
        q = quat_from_euler(math.radians(yaw), math.radians(pitch))
        r_bp = quat_to_matrix(q) @ R_BODY_OPTICAL
        ptz_view = ptz.render(r_bp.T @ r_b, r_bp.T @ t_b, rng=rng, noise=noise)
        omni_view = omni.render(r_bo.T @ r_b, r_bo.T @ (t_b - t_bo), rng=rng, noise=noise)
        entries.append({
            "ptz": _write(out, f"ptz_{i:03d}.png", ptz_view.image),
            "omni": _write(out, f"omni_{i:03d}.png", omni_view.image),
            "zoom_mm": EXTRINSICS_ZOOM_MM,
            "attitude_deg": [round(a, 6) for a in np.degrees(euler_from_quat(q))],
        })  # fmt: skip
        _progress("placements", i + 1, views)
    ypr = np.degrees(euler_from_quat(matrix_to_quat(r_bo @ R_BODY_OPTICAL.T)))
    truth = {"ypr_deg": list(ypr), "t_bo_m": list(t_bo), "back_tilt_deg": list(rig.omni.back_tilt_deg)}
    _finish(
        out,
        board,
        {"camera": "rig", "size": [rig.ptz.width, rig.ptz.height], "truth": truth, "views": entries},
    )
