"""A live capture's bookkeeping, on views rendered where the truth is known: which view adds a part of
the image or a board pose, what is still missing in words, the recorder saving steady views only (PTZ at
its zoom steps, one omni lens cut from the dual image, PTZ and omni together with the attitude), and
frames of another size than the rig's named."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.calibrate.capture_sim import ptz_camera
from teleview.calibrate.coverage import Coverage
from teleview.calibrate.recorder import CaptureError, ViewRecorder
from teleview.calibrate.synthetic import Renderer, _rotation_towards
from teleview.common.board import Board
from teleview.common.geometry import R_BODY_OPTICAL, quat_from_euler, quat_to_matrix
from teleview.common.rig import load_rig
from teleview.ground.compositor import Frame

BOARD = Board.parse("charuco:9x6,0.04,0.03")
RIG = load_rig(None)


def _pose(direction: tuple[float, float, float], distance: float, tilt: tuple[float, float] = (0.0, 0.0)):
    d = np.asarray(direction, np.float64)
    rotation = _rotation_towards(d / np.linalg.norm(d), tilt, 0.0)
    centre = d / np.linalg.norm(d) * distance
    width, height = (n * BOARD.square_m for n in BOARD.squares)
    return rotation, centre - rotation @ np.array([width / 2, height / 2, 0.0])


def _ptz_view(direction: tuple[float, float, float], tilt: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    renderer = Renderer(ptz_camera(RIG, 5.0), BOARD)
    view = renderer.render(*_pose(direction, 1.0, tilt), rng=np.random.default_rng(0), noise=1.0)
    return cv2.cvtColor(view.image, cv2.COLOR_GRAY2BGR)


def test_a_view_is_worth_saving_for_new_cells_or_a_new_pose_and_the_rest_is_named() -> None:
    coverage = Coverage((1920, 1080), wanted=5, tilt_deg=20)
    left = np.array([[100.0 + 50 * i, 100.0 + 100 * j] for i in range(8) for j in range(5)])  # 4 cells
    assert coverage.worth(left, "frontal") == "4 new cells"
    coverage.add(left, "frontal")
    assert coverage.worth(left, "frontal") is None  # nothing new
    assert coverage.worth(left, "tilted left") == "a board tilted left"
    missing = coverage.missing()
    assert "the board in the bottom right" in missing and "the board in the top left" not in missing
    assert "a board tilted up" in missing and "a board frontal" not in missing
    assert coverage.grid_text()[0].startswith("#") and "." in coverage.grid_text()[-1]


def test_the_pose_names_the_way_the_board_is_turned() -> None:
    coverage = Coverage((1920, 1080), wanted=5, tilt_deg=20)
    k = ptz_camera(RIG, 5.0).k
    points = BOARD.points()
    for tilt, name in (((0.0, 0.0), "frontal"), ((0.0, 0.5), "tilted left"), ((0.0, -0.5), "tilted right"),
                       ((0.5, 0.0), "tilted down"), ((-0.5, 0.0), "tilted up")):  # fmt: skip
        rotation, translation = _pose((0.0, 0.0, 1.0), 1.0, tilt)
        pixels, _ = cv2.projectPoints(points, cv2.Rodrigues(rotation)[0], translation, k, None)
        normalised = (pixels.reshape(-1, 2) - k[:2, 2]) / np.diag(k)[:2]
        assert coverage.pose(points, normalised) == name, tilt


def test_a_fisheyes_cells_outside_its_circle_need_nothing() -> None:
    lens = RIG.omni.front.model()
    coverage = Coverage((lens.width, lens.height), wanted=5, lens_field=lens.field(lens.width, lens.height))
    assert coverage.grid_text()[0][0] == " " and coverage.grid_text()[1][2] == "."


def test_the_recorder_saves_steady_views_at_a_zoom_step_and_keeps_capture_json(tmp_path: Path) -> None:
    recorder = ViewRecorder(tmp_path, RIG, BOARD, "ptz", wanted=2, zooms=(5.0, 10.0))
    picture = _ptz_view((0.1, 0.05, 1.0))
    assert recorder.offer(Frame(picture, 1, 7.0), None, None) is None
    assert "not a step: set it to 5 mm" in recorder.note
    assert recorder.offer(Frame(picture, 2, 5.0), None, None) is None  # the first sighting: steady?
    assert recorder.note == "hold the board (and the gimbal) still"
    assert recorder.offer(Frame(picture, 2, 5.0), None, None) is None  # the same frame: not a second look
    saved = recorder.offer(Frame(picture, 3, 5.0), None, None)
    assert saved is not None and saved.startswith("saved ptz_z5_000.png: ")
    assert recorder.offer(Frame(picture, 4, 5.0), None, None) is None  # the same view again adds nothing
    meta = json.loads((tmp_path / "capture.json").read_text())
    assert meta["camera"] == "ptz" and meta["views"] == [{"file": "ptz_z5_000.png", "zoom_mm": 5.0}]
    assert (tmp_path / "ptz_z5_000.png").exists() and not recorder.complete
    assert recorder.message()["step"] == "5 mm" and recorder.message()["saved"] == 1


def test_the_recorder_cuts_one_lens_from_the_dual_image(tmp_path: Path) -> None:
    lens = RIG.omni.front.model()
    view = Renderer(RIG.omni.camera(), BOARD).render(
        *_pose((-1.0, 0.2, -0.4), 0.45), rng=np.random.default_rng(1)
    )
    dual = cv2.cvtColor(view.image, cv2.COLOR_GRAY2BGR)
    recorder = ViewRecorder(tmp_path, RIG, BOARD, "omni", wanted=3, lens="back")
    recorder.offer(None, Frame(dual, 1), None)
    saved_as = recorder.offer(None, Frame(dual, 2), None)
    assert saved_as is not None and saved_as.startswith("saved view000.png: "), recorder.note
    saved = cv2.imread(str(tmp_path / "view000.png"), cv2.IMREAD_GRAYSCALE)
    assert saved.shape == (lens.height, lens.width)
    assert json.loads((tmp_path / "capture.json").read_text())["camera"] == "omni.back"


def test_the_recorder_pairs_the_ptz_and_omni_views_with_the_attitude(tmp_path: Path) -> None:
    board = Board.parse("charuco:6x4,0.12,0.09")
    yaw, pitch = 10.0, -5.0
    q = quat_from_euler(math.radians(yaw), math.radians(pitch))
    r_bp = quat_to_matrix(q) @ R_BODY_OPTICAL
    r_b = _rotation_towards(r_bp[:, 2], (0.0, 0.0), 0.0)
    width, height = (n * board.square_m for n in board.squares)
    t_b = r_bp[:, 2] * 1.0 - r_b @ np.array([width / 2, height / 2, 0.0])
    rng = np.random.default_rng(2)
    ptz = Renderer(ptz_camera(RIG, 5.0), board).render(r_bp.T @ r_b, r_bp.T @ t_b, rng=rng)
    omni = Renderer(RIG.omni.camera(), board).render(
        RIG.omni.r_bo().T @ r_b, RIG.omni.r_bo().T @ (t_b - RIG.omni.t_bo()), rng=rng
    )
    images = [cv2.cvtColor(v.image, cv2.COLOR_GRAY2BGR) for v in (ptz, omni)]

    def frames(n: int) -> tuple[Frame, Frame]:  # the n-th frames of both cameras: the same pictures
        return Frame(images[0], 2 * n, 5.0), Frame(images[1], 2 * n + 1, 5.0)

    recorder = ViewRecorder(tmp_path, RIG, board, "rig", wanted=4)
    assert recorder.offer(*frames(0), None) is None and "waiting" in recorder.note
    recorder.offer(*frames(1), q)
    assert recorder.offer(*frames(1), q) is None  # the same frames again: no evidence of standing still
    assert recorder.offer(*frames(2), q) is not None, recorder.note
    entry = json.loads((tmp_path / "capture.json").read_text())["views"][0]
    assert entry["ptz"] == "ptz_000.png" and entry["omni"] == "omni_000.png" and entry["zoom_mm"] == 5.0
    assert entry["attitude_deg"][:2] == pytest.approx([yaw, pitch], abs=1e-6)


def test_frames_of_another_size_than_the_rigs_are_named(tmp_path: Path) -> None:
    recorder = ViewRecorder(tmp_path, RIG, BOARD, "ptz", wanted=2)
    small = cv2.resize(_ptz_view((0.0, 0.0, 1.0)), (960, 540))
    with pytest.raises(CaptureError, match="the PTZ frames are 960x540, the rig's 1920x1080"):
        recorder.offer(Frame(small, 1, 5.0), None, None)
