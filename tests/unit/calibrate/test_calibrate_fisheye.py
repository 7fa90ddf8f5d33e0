"""The fisheye calibration against known truth: views of a ChArUco board rendered through the seed's
Insta360 Air lens (with sensor noise) give back its focal length and principal point within 0.5 % and a
projection within 0.3 px of the truth's over the whole 190° lens; too few views, and a view far worse
than the rest, are named."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from teleview.calibrate.fisheye import (
    CalibrationError,
    Detection,
    calibrate_fisheye,
    projection_error_px,
)
from teleview.calibrate.synthetic import render_views
from teleview.common.board import Board, BoardError
from teleview.common.cameras import KannalaBrandt, insta360_air_lens

LENS = insta360_air_lens()
BOARD = Board()


@pytest.fixture(scope="module")
def detections() -> list[Detection]:
    points, found = BOARD.points(), []
    for i, view in enumerate(render_views(LENS, BOARD, 24, seed=3, noise=2.0)):
        detected = BOARD.detect(view.image)
        if detected is not None:
            found.append(Detection(f"view{i:02d}", points[detected[0]], detected[1]))
    assert len(found) >= 20, f"the board was found in {len(found)} of 24 views"
    return found


def test_the_lens_comes_back_within_half_a_percent_and_a_third_of_a_pixel(
    detections: list[Detection],
) -> None:
    fit = calibrate_fisheye(detections, (LENS.width, LENS.height))
    got: KannalaBrandt = fit.lens
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(got, name) / getattr(LENS, name) - 1) < 0.005, (
            name,
            getattr(got, name),
            getattr(LENS, name),
        )
    assert projection_error_px(LENS, got) < 0.3  # every pixel of the lens, out to its 95° rim
    assert fit.rms_px < 0.3 and not fit.dropped
    assert all(v.rms_px < 0.5 for v in fit.views)


def test_a_view_far_worse_than_the_rest_is_dropped_with_the_reason(detections: list[Detection]) -> None:
    rng = np.random.default_rng(0)
    bad = dataclasses.replace(
        detections[0], pixels=detections[0].pixels + rng.normal(0, 4.0, detections[0].pixels.shape)
    )
    fit = calibrate_fisheye([bad, *detections[1:]], (LENS.width, LENS.height))
    assert [name for name, _ in fit.dropped] == [bad.name]
    assert "reprojection error" in fit.dropped[0][1] and "the median" in fit.dropped[0][1]
    assert abs(fit.lens.fx / LENS.fx - 1) < 0.005


def test_too_few_views_are_named(detections: list[Detection]) -> None:
    with pytest.raises(CalibrationError, match=r"5 views with the board found; at least 10 are needed"):
        calibrate_fisheye(detections[:5], (LENS.width, LENS.height))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("charuco:9x6,0.04", "expected charuco"),
        ("chessboard:2x6,0.04", "at least 3x3"),
        ("charuco:9x6,0.04,0.05", "marker must be smaller"),
        ("dots:9x6,0.04", "expected charuco"),
    ],
)
def test_a_bad_board_is_named(text: str, message: str) -> None:
    with pytest.raises(BoardError, match=message):
        Board.parse(text)


def test_a_chessboard_is_found_too() -> None:
    board = Board.parse("chessboard:9x6,0.04")
    view = render_views(LENS, board, 1, seed=11)[0]
    detected = board.detect(view.image)
    assert detected is not None and len(detected[0]) == 8 * 5
