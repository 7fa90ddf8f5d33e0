"""Dense disparity by ``teleview stereo disparity --method bm|sgbm``: fewer bad pixels than OpenCV's
StereoBM at its best block size on Middlebury's Motorcycle pair, occlusions found by the left-right check
and filled with background, flags checked, and the tool run as a user runs it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.cell import stereo_commands
from teleview.cell.bench_stereo import Pair, bad_pixel_rate, best_stereo_bm, motorcycle
from teleview.cell.stereo import StereoError
from teleview.cell.stereo_match import (
    DEFAULT_MAX_DISPARITY,
    Matcher,
    consistent,
    fill_holes,
)
from teleview.common.cli import main
from teleview.harness.processes import run_teleview

BACKGROUND_PX, FOREGROUND_PX = 8, 24
FG_START, FG_END = 100, 170  # the foreground's columns in the left image
#: Left columns of background hidden from the right camera by the foreground.
OCCLUDED = slice(FG_START - (FOREGROUND_PX - BACKGROUND_PX), FG_START)


@pytest.fixture(scope="module")
def pair() -> Pair:
    return motorcycle()


def occluding_pair() -> tuple[np.ndarray, np.ndarray]:
    """A textured foreground at 24 px in front of a textured background at 8 px: the 16 columns left of
    the foreground in the left image are background the right camera cannot see."""
    rng = np.random.default_rng(0)
    height, width = 120, 240
    background, foreground = (
        cv2.GaussianBlur(rng.integers(0, 256, (height, width + 32), dtype=np.uint8), (3, 3), 0)
        for _ in range(2)
    )
    cols = np.arange(width)
    left = np.where((cols >= FG_START) & (cols < FG_END), foreground[:, cols], background[:, cols])
    hidden = (cols >= FG_START - FOREGROUND_PX) & (cols < FG_END - FOREGROUND_PX)
    right = np.where(hidden, foreground[:, cols + FOREGROUND_PX], background[:, cols + BACKGROUND_PX])
    return np.ascontiguousarray(left, np.uint8), np.ascontiguousarray(right, np.uint8)


def test_the_default_beats_stereo_bm_at_its_best_block_size_on_a_real_pair(pair: Pair) -> None:
    block, bm_rate = best_stereo_bm(pair)
    ours = Matcher(max_disparity=pair.max_disparity)(pair.left, pair.right)
    rate = bad_pixel_rate(ours, pair.truth)
    print(f"bad pixels: StereoBM block {block} {bm_rate:.1%}, {Matcher().method} {rate:.1%}")
    assert ours.dtype == np.float32 and ours.shape == pair.truth.shape
    assert rate < bm_rate
    assert rate < 0.10  # 7.5 % measured; StereoBM's best about 26 %
    assert bad_pixel_rate(Matcher("bm", pair.max_disparity)(pair.left, pair.right), pair.truth) < bm_rate


@pytest.mark.parametrize("method", ["bm", "sgbm"])
def test_the_left_right_check_makes_the_occluded_strip_holes(method: str) -> None:
    left, right = occluding_pair()
    disp = Matcher(method, 32, fill=False)(left, right)
    rows = slice(10, -10)
    strip = disp[rows, OCCLUDED.start + 2 : OCCLUDED.stop - 2]
    background = disp[rows, 40 : OCCLUDED.start - 4]
    foreground = disp[rows, FG_START + 8 : FG_END - 8]
    assert np.isnan(strip).mean() > 0.95
    assert np.isfinite(background).mean() > 0.95 and np.nanmedian(background) == pytest.approx(8, abs=0.5)
    assert np.isfinite(foreground).mean() > 0.95 and np.nanmedian(foreground) == pytest.approx(24, abs=0.5)
    filled = Matcher(method, 32)(left, right)
    assert not np.isnan(filled).any()
    assert np.median(filled[rows, OCCLUDED]) == pytest.approx(BACKGROUND_PX, abs=1)  # background, not 24


def test_a_match_the_right_view_contradicts_is_a_hole() -> None:
    d_left = np.array([[5.0, 5.0, 5.0, 9.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]], np.float32)
    d_right = np.full_like(d_left, 5.0)
    d_right[0, 0] = np.nan
    checked = consistent(d_left, d_right)
    assert np.isnan(checked[0, 3])  # 9 px points at a right pixel that says 5
    assert np.isnan(checked[0, 5])  # its match, column 0, has no disparity
    assert checked[0, 6] == 5.0 and checked[0, 11] == 5.0
    assert consistent(d_left + 0.9, d_right)[0, 8] == pytest.approx(5.9)  # within 1 px


def test_fill_takes_the_farther_neighbour_and_leaves_no_nan() -> None:
    nan = np.nan
    disp = np.array(
        [[nan, 3.0, nan, nan, 9.0, nan], [nan, nan, nan, nan, nan, nan], [2.0, nan, 7.0, 7.0, nan, nan]],
        np.float32,
    )
    filled = fill_holes(disp)
    assert filled[0].tolist() == [3.0, 3.0, 3.0, 3.0, 9.0, 9.0]
    assert filled[2].tolist() == [2.0, 2.0, 7.0, 7.0, 7.0, 7.0]
    assert not np.isnan(filled).any()  # the empty row from its columns
    assert np.isnan(fill_holes(np.full((2, 3), np.nan, np.float32))).all()


@pytest.mark.parametrize(
    ("settings", "named"),
    [
        ({"method": "census"}, "method 'census'"),
        ({"max_disparity": 40}, "max disparity 40"),
        ({"method": "bm", "block": 3}, "block size 3: bm needs an odd size within 5..255"),
        ({"method": "sgbm", "block": 6}, "block size 6"),
    ],
)
def test_bad_settings_are_named(settings: dict[str, object], named: str) -> None:
    with pytest.raises(StereoError, match=named):
        Matcher(**settings)  # type: ignore[arg-type]


def test_pairs_that_cannot_be_matched_are_named() -> None:
    left, right = occluding_pair()
    with pytest.raises(StereoError, match="left is 240x120, right 200x120"):
        Matcher()(left, np.ascontiguousarray(right[:, :200]))
    with pytest.raises(StereoError, match="max disparity 256: must be below the image width, 240"):
        Matcher(max_disparity=256)(left, right)
    with pytest.raises(StereoError, match="block size 121: larger than the 240x120 image"):
        Matcher("bm", 32, 121)(left, right)


@pytest.fixture(scope="module")
def pngs(pair: Pair, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("motorcycle")
    for name, img in (("left", pair.left), ("right", pair.right)):
        assert cv2.imwrite(str(out / f"{name}.png"), img)
    return out / "left.png", out / "right.png"


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--max-disparity", "50"], "--max-disparity 50: must be a positive multiple of 16"),
        (["--block", "4"], "--block 4: sgbm needs an odd block size within 1..21"),
        (["--method", "bm", "--block", "3"], "--block 3: bm needs an odd block size within 5..255"),
        (["--method", "sgbm", "--ranges", "0:64"], "--ranges is for --method seed"),
        (["--method", "seed", "--max-disparity", "64"], "--max-disparity is for --method sgbm or bm"),
        (["--method", "census"], "--method: invalid choice: 'census'"),
        (["--max-disparity", "1024"], "max disparity 1024: must be below the image width, 741"),
    ],
)
def test_bad_flags_are_one_line_naming_them(
    flags: list[str],
    named: str,
    pngs: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["stereo", "disparity", str(pngs[0]), str(pngs[1]), "--out", str(tmp_path / "d.npy"), *flags]
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse's own checks
        status = exc.code  # type: ignore[assignment]
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "error" in line]
    assert status == 2, err
    assert len(lines) == 1 and named in lines[0], err
    assert not (tmp_path / "d.npy").exists()


def test_help_gives_the_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["stereo", "disparity", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert stereo_commands.MAX_DISPARITY == DEFAULT_MAX_DISPARITY
    assert f"(default {DEFAULT_MAX_DISPARITY})" in text and "Default: sgbm" in text
    assert "--no-fill to leave them NaN" in text


def test_the_tool_on_the_real_pair_as_a_user_runs_it(
    pngs: tuple[Path, Path], pair: Pair, tmp_path: Path
) -> None:
    out = tmp_path / "d.npy"
    done = run_teleview("stereo", "disparity", str(pngs[0]), str(pngs[1]), "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "(sgbm): 100.0 % valid" in done.stdout, done.stdout
    disp = np.load(out)
    assert disp.dtype == np.float32 and disp.shape == pair.truth.shape and not np.isnan(disp).any()
    assert bad_pixel_rate(disp, pair.truth) < 0.10
    done = run_teleview(
        "stereo", "disparity", str(pngs[0]), str(pngs[1]), "--out", str(out), "--method", "bm", "--no-fill"
    )
    assert done.returncode == 0, done.stderr
    holes = np.load(out)
    assert np.isnan(holes).any() and bad_pixel_rate(holes, pair.truth) > bad_pixel_rate(disp, pair.truth)


def test_the_bench_prints_every_method(pair: Pair) -> None:
    done = run_teleview("bench", "stereo", "--repeat", "1")
    assert done.returncode == 0, done.stderr
    for name in ("OpenCV StereoBM, block", "StereoSGBM", "--method bm", "--method sgbm", "--method seed"):
        assert name in done.stdout, done.stdout
    assert "disparities 0..63 px searched" in done.stdout
