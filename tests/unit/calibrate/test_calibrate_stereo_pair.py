"""The stereo calibration against known truth: views of a ChArUco board rendered through the simulated
cell's pair (a little distortion, the right camera a little turned and off its line, sensor noise) give
back the baseline within 0.5 %, each focal length within 0.5 % and a rectification that lines the true
corners up along the rows within 0.3 px rms (measured: about 0.01 px rms, 0.1 px at most); a pair far
worse than the rest, too few pairs, and pairs the board is not in both halves of are named."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from teleview.calibrate.stereo_pair import (
    MIN_PAIRS,
    PairDetection,
    StereoCalibrationError,
    calibrate_stereo,
    cell_pair,
    pair_detection,
    project,
    rectification,
    rectified_row_errors,
    render_stereo_views,
)
from teleview.cell.sim_cell import SimCell
from teleview.cell.stereo import Calibration, Rectifier
from teleview.common.board import Board
from teleview.common.cameras import F64

BOARD = Board()
TRUTH = cell_pair(0.03)

Pose = tuple[F64, F64]


@pytest.fixture(scope="module")
def pairs() -> tuple[list[PairDetection], list[Pose]]:
    """The board found in both views of 25 rendered pairs, and each one's true pose in the left camera."""
    found, poses = [], []
    for i, (left, right) in enumerate(render_stereo_views(TRUTH, BOARD, 25, seed=3, noise=2.0)):
        pair = pair_detection(f"{i:03d}", BOARD, BOARD.detect(left.image), BOARD.detect(right.image))
        if isinstance(pair, PairDetection):
            found.append(pair)
            poses.append((left.rotation, left.translation))
    assert len(found) >= 22, f"the board was found in both views of {len(found)} of 25 pairs"
    return found, poses


def true_corners(poses: list[Pose]) -> list[tuple[F64, F64]]:
    """The board's corners where the true cameras see them (inside both images), noise-free."""
    out = []
    width, height = TRUTH.size
    for rotation, translation in poses:
        left = project(BOARD.points(), rotation, translation, TRUTH.k1, TRUTH.d1)
        right = project(
            BOARD.points(), TRUTH.r @ rotation, TRUTH.r @ translation + TRUTH.t, TRUTH.k2, TRUTH.d2
        )
        inside = np.all((left >= 0) & (left <= (width - 1, height - 1)), axis=1)
        inside &= np.all((right >= 0) & (right <= (width - 1, height - 1)), axis=1)
        out.append((left[inside], right[inside]))
    return out


def test_the_pair_comes_back_within_half_a_percent_and_rows_within_a_third_of_a_pixel(
    pairs: tuple[list[PairDetection], list[Pose]],
) -> None:
    detections, poses = pairs
    fit = calibrate_stereo(detections, TRUTH.size)
    got = fit.calibration
    assert abs(got.baseline_m / TRUTH.baseline_m - 1) < 0.005, (got.baseline_m, TRUTH.baseline_m)
    assert got.t[0] < 0  # OpenCV's (and Rectifier's) sense: x_right = R x_left + t
    for name, mine, true in (("left", got.k1, TRUTH.k1), ("right", got.k2, TRUTH.k2)):
        for axis in (0, 1):
            assert abs(mine[axis, axis] / true[axis, axis] - 1) < 0.005, (name, axis, mine, true)
    rows = rectified_row_errors(got, true_corners(poses))
    assert np.sqrt(np.mean(rows**2)) < 0.3 and np.max(np.abs(rows)) < 0.5, (
        np.sqrt(np.mean(rows**2)),
        np.max(np.abs(rows)),
    )
    # The fit's own measure, over the found (noisy) corners: the detection noise, then the rectification.
    assert fit.rows_rms_px < 0.3 and fit.rows_max_px < 1.5, (fit.rows_rms_px, fit.rows_max_px)
    assert fit.rms_px < 0.3 and not fit.dropped
    assert all(v.rms_left_px < 0.5 and v.rms_right_px < 0.5 for v in fit.views)


def test_the_row_measure_is_the_rectifiers_rectification() -> None:
    """A rectified pixel that ``Rectifier``'s maps take from a raw pixel is where the measure puts it."""
    r1, _, p1, _ = rectification(TRUTH)
    maps = Rectifier(TRUTH).maps[0]
    rectified = np.array([[100.0, 80.0], [640.0, 480.0], [1150.0, 900.0]])
    raw = np.array([[maps[0][int(y), int(x)], maps[1][int(y), int(x)]] for x, y in rectified], np.float64)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
    back = cv2.undistortPoints(raw.reshape(-1, 1, 2), TRUTH.k1, TRUTH.d1, None, r1, p1, criteria)
    assert np.allclose(np.asarray(back).reshape(-1, 2), rectified, atol=0.02)


def test_the_truth_lines_its_own_corners_up_exactly(pairs: tuple[list[PairDetection], list[Pose]]) -> None:
    rows = rectified_row_errors(TRUTH, true_corners(pairs[1]))
    assert np.max(np.abs(rows)) < 1e-6


def test_a_pair_far_worse_than_the_rest_is_dropped_with_the_reason(
    pairs: tuple[list[PairDetection], list[Pose]],
) -> None:
    detections = pairs[0]
    rng = np.random.default_rng(0)
    bad = dataclasses.replace(
        detections[0], right=detections[0].right + rng.normal(0, 4.0, detections[0].right.shape)
    )
    fit = calibrate_stereo([bad, *detections[1:]], TRUTH.size)
    assert [name for name, _ in fit.dropped] == [bad.name]
    assert "reprojection error" in fit.dropped[0][1] and "the median" in fit.dropped[0][1]
    assert bad.name not in {v.name for v in fit.views}
    assert abs(fit.calibration.baseline_m / TRUTH.baseline_m - 1) < 0.005


def test_too_few_pairs_are_named(pairs: tuple[list[PairDetection], list[Pose]]) -> None:
    with pytest.raises(StereoCalibrationError, match=rf"5 pairs .* at least {MIN_PAIRS} are needed"):
        calibrate_stereo(pairs[0][:5], TRUTH.size)


def test_a_pair_without_the_board_in_both_halves_says_which() -> None:
    ids = np.arange(10)
    seen = (ids, np.zeros((10, 2)))
    assert pair_detection("a", BOARD, None, None) == "board found in neither view"
    assert pair_detection("a", BOARD, seen, None) == "board found in the left view only"
    assert pair_detection("a", BOARD, None, seen) == "board found in the right view only"
    few = (np.arange(7, 20), np.zeros((13, 2)))
    assert pair_detection("a", BOARD, seen, few) == "3 corners seen by both cameras, at least 6 needed"
    both = pair_detection("a", BOARD, (ids, np.ones((10, 2))), (ids[::-1], np.ones((10, 2)) * 2))
    assert isinstance(both, PairDetection) and len(both.board) == 10


def test_a_chessboard_found_from_its_other_corner_in_one_view_is_turned_round() -> None:
    board = Board.parse("chessboard:4x3,0.04")  # 3 x 2 inner corners
    left = np.array([[100.0, 100], [140, 100], [180, 100], [100, 140], [140, 140], [180, 140]])
    ids = np.arange(6)
    pair = pair_detection("a", board, (ids, left), (ids, left[::-1] - (20, 0)))
    assert isinstance(pair, PairDetection)
    assert np.allclose(pair.right, left - (20, 0)) and np.allclose(pair.board, board.points())


def test_the_truth_is_the_cells_pair() -> None:
    """Focal length, baseline and size as the simulated cell's; the right camera to the left's right."""
    cell = SimCell(noise=0)
    assert TRUTH.size == cell.size and TRUTH.k1[0, 0] == cell.focal_px
    assert abs(TRUTH.baseline_m - cell.baseline_m) < 1e-12
    centre = -TRUTH.r.T @ TRUTH.t  # the right camera's centre in the left's frame
    assert centre[0] > 0.0299 and isinstance(TRUTH, Calibration)
