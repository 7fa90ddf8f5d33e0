"""``teleview calibrate stereo`` as a user runs it: pairs rendered through the simulated cell's pair
(``capture_stereo``, what ``calibrate capture --sim --camera stereo`` writes), the pair fitted and
written as the calibration file that ``teleview stereo disparity --calib`` reads, which then gives a
rendered plane's true disparity; bad input named, and no file half-written."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.calibrate.stereo_command import capture_stereo
from teleview.calibrate.stereo_pair import rectification
from teleview.calibrate.synthetic import Pinhole
from teleview.cell.sim_cell import texture
from teleview.cell.stereo import Calibration
from teleview.common.cameras import pixel_grid
from teleview.harness.processes import run_teleview

BASELINE_M = 0.03


@pytest.fixture(scope="module")
def views(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stereo-views")
    capture_stereo(out, "charuco:9x6,0.04,0.03", views=25, seed=3, noise=2.0, baseline_m=BASELINE_M)
    assert len(list(out.glob("left_*.png"))) == 25 and len(list(out.glob("right_*.png"))) == 25
    return out


@pytest.fixture(scope="module")
def calibrated(
    views: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, Path, subprocess.CompletedProcess[str]]:
    where = tmp_path_factory.mktemp("stereo-fit")
    out, picture = where / "stereo.yaml", where / "residuals.png"
    done = run_teleview(
        "calibrate", "stereo", "--views", str(views), "--out", str(out), "--residuals", str(picture)
    )
    assert done.returncode == 0, done.stderr
    return out, picture, done


def truth(views: Path) -> Calibration:
    known = json.loads((views / "capture.json").read_text())["truth"]
    return Calibration(
        **{key: np.array(known[key], np.float64) for key in ("k1", "d1", "k2", "d2", "r", "t")},
        size=tuple(known["size"]),
    )


def test_the_fitted_pair_is_written_as_the_calibration_file_with_its_errors(
    views: Path, calibrated: tuple[Path, Path, subprocess.CompletedProcess[str]]
) -> None:
    out, picture, done = calibrated
    known, got = truth(views), Calibration.load(out)
    assert abs(got.baseline_m / known.baseline_m - 1) < 0.005, (got.baseline_m, known.baseline_m)
    for mine, true in ((got.k1, known.k1), (got.k2, known.k2)):
        assert abs(mine[0, 0] / true[0, 0] - 1) < 0.005 and abs(mine[1, 1] / true[1, 1] - 1) < 0.005
    header = out.read_text().splitlines()[0]
    assert header.startswith("# teleview calibrate stereo, ") and "rectified rows rms" in header, header
    assert "000 " in done.stdout and "baseline " in done.stdout and "rows rms" in done.stdout
    assert picture.stat().st_size > 1000
    assert not list(out.parent.glob(".*.tmp"))


def plane_pair(pair: Calibration, depth_m: float) -> list[np.ndarray]:
    """Both raw views (distorted, not rectified) of a textured plane ``depth_m`` ahead of the left camera
    and square to its axis, through ``pair``'s cameras."""
    tex, texel_m = texture(2048), 0.0003
    width, height = pair.size
    images = []
    for k, d, r, t in ((pair.k1, pair.d1, np.eye(3), np.zeros(3)), (pair.k2, pair.d2, pair.r, pair.t)):
        rays, _ = Pinhole(k, d, width, height).unproject(pixel_grid(width, height))
        centre, along = -r.T @ t, rays.reshape(height, width, 3) @ r  # in the left camera's frame
        hit = centre + along * ((depth_m - centre[2]) / along[..., 2])[..., None]
        map_x = (hit[..., 0] / texel_m + tex.shape[1] / 2).astype(np.float32)
        map_y = (hit[..., 1] / texel_m + tex.shape[0] / 2).astype(np.float32)
        images.append(np.asarray(cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR), np.uint8))
    return images


def test_stereo_disparity_takes_the_file_and_gives_a_planes_true_disparity(
    views: Path, calibrated: tuple[Path, Path, subprocess.CompletedProcess[str]], tmp_path: Path
) -> None:
    out, _, _ = calibrated
    depth_m = 0.6
    for side, image in zip(("left", "right"), plane_pair(truth(views), depth_m), strict=True):
        cv2.imwrite(str(tmp_path / f"{side}.png"), image)
    done = run_teleview(
        "stereo", "disparity", str(tmp_path / "left.png"), str(tmp_path / "right.png"),
        "--calib", str(out), "--out", str(tmp_path / "d.npy"),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    centre = np.load(tmp_path / "d.npy")[380:580, 540:740]
    focal_px = rectification(Calibration.load(out))[2][0, 0]
    expected = focal_px * BASELINE_M / depth_m  # about 82 px
    assert np.isfinite(centre).mean() > 0.95
    assert abs(float(np.nanmedian(centre)) - expected) < 0.5, (float(np.nanmedian(centre)), expected)


def copy_pairs(views: Path, to: Path, numbers: range) -> Path:
    to.mkdir()
    shutil.copy(views / "capture.json", to)
    for n in numbers:
        for side in ("left", "right"):
            shutil.copy(views / f"{side}_{n:03d}.png", to)
    return to


def shrink(path: Path) -> None:
    image = cv2.imread(str(path))
    assert image is not None
    cv2.imwrite(str(path), cv2.resize(image, (640, 480)))


def bad_views(case: str, views: Path, where: Path) -> tuple[Path, list[str]]:
    """A folder of views that is wrong in the way ``case`` names, and extra flags."""
    if case == "no views":
        where.mkdir()
        return where, []
    if case == "too few pairs":
        return copy_pairs(views, where, range(4)), []
    if case == "a board never found":  # a chessboard is looked for slowly where there is none: two pairs
        return copy_pairs(views, where, range(2)), ["--board", "chessboard:12x10,0.02"]
    folder = copy_pairs(views, where, range(1))
    if case == "a pair missing its other half":
        (folder / "right_000.png").unlink()
    elif case == "halves of different sizes":
        shrink(folder / "right_000.png")
    else:  # views of another size than the capture's
        shrink(folder / "left_000.png")
        shrink(folder / "right_000.png")
    return folder, []


@pytest.mark.parametrize(
    ("case", "named"),
    [
        ("no views", "no left_NNN/right_NNN views (PNG or JPEG) there"),
        ("too few pairs", "4 pairs with the board found in both views; at least 10 are needed"),
        ("a board never found", "the board (chessboard 12x10) is in none of the 2 pairs"),
        ("a pair missing its other half", "left_000.png has no right_000 beside it"),
        ("halves of different sizes", "the two halves of a pair must be the same size"),
        ("views not of the capture's size", "are 640x480, the capture's (capture.json) 1280x960"),
    ],
)
def test_bad_views_are_named_and_nothing_is_written(
    case: str, named: str, views: Path, tmp_path: Path
) -> None:
    folder, flags = bad_views(case, views, tmp_path / "views")
    out = tmp_path / "stereo.yaml"
    done = run_teleview("calibrate", "stereo", "--views", str(folder), "--out", str(out), *flags)
    assert done.returncode == 2 and named in done.stderr, done.stderr
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
