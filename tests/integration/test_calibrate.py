"""``teleview calibrate capture --sim`` and ``teleview calibrate fisheye`` as a user runs them: views
rendered from the simulated rig, the lens fitted and written into a rig file that teleview reads, with
the residuals; bad input named, and no rig file half-written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from teleview.common.rig import load_rig
from teleview.harness.processes import run_teleview


@pytest.fixture(scope="module")
def views(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("views")
    done = run_teleview("calibrate", "capture", "--sim", "--views", "24", "--seed", "3", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert len(list(out.glob("view*.png"))) == 24
    return out


def test_the_fitted_lens_goes_into_a_rig_file_with_its_errors(views: Path, tmp_path: Path) -> None:
    rig, picture = tmp_path / "rig.yaml", tmp_path / "residuals.png"
    done = run_teleview(
        "calibrate", "fisheye", "--views", str(views), "--out", str(rig), "--residuals", str(picture)
    )
    assert done.returncode == 0, done.stderr
    truth = json.loads((views / "capture.json").read_text())["truth"]
    lens = load_rig(rig).omni.front
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(lens, name) / truth[name] - 1) < 0.005, (name, getattr(lens, name), truth[name])
    header = rig.read_text().splitlines()[0]
    assert header.startswith("# teleview calibrate fisheye, ") and "omni.front rms" in header
    assert "rms" in done.stdout and "view000.png" in done.stdout
    assert picture.stat().st_size > 1000


def test_too_few_views_are_named_and_nothing_is_written(tmp_path: Path) -> None:
    few = tmp_path / "few"
    assert run_teleview("calibrate", "capture", "--sim", "--views", "4", "--out", str(few)).returncode == 0
    rig = tmp_path / "rig.yaml"
    done = run_teleview("calibrate", "fisheye", "--views", str(few), "--out", str(rig))
    assert done.returncode == 2 and "4 views with the board found; at least 10 are needed" in done.stderr
    assert not rig.exists()


def test_views_of_another_size_than_the_rigs_lens_are_named(views: Path, tmp_path: Path) -> None:
    other = tmp_path / "other.yaml"
    other.write_text("omni:\n  front: {width: 1000, height: 1000, cx: 499.5, cy: 499.5}\n")
    done = run_teleview(
        "calibrate", "fisheye", "--views", str(views), "--config", str(other), "--out", str(other)
    )
    assert done.returncode == 2 and "the rig's omni.front lens 1000x1000" in done.stderr, done.stderr
    assert other.read_text().startswith("omni:")  # untouched


def test_a_board_never_found_or_not_the_views_is_named(views: Path, tmp_path: Path) -> None:
    """A chessboard larger than what the views show is found in none; a smaller one is found inside the
    ChArUco board's squares, and the fit says the views may be of another board. (A search for a board
    that is not there is slow: a few views show each.)"""
    few, some = tmp_path / "few", tmp_path / "some"
    for folder, count in ((few, 4), (some, 12)):  # 12: enough views for a fit to start
        folder.mkdir()
        for i in range(count):
            shutil.copy(views / f"view{i:03d}.png", folder / f"view{i:03d}.png")
    done = run_teleview(
        "calibrate",
        "fisheye",
        "--views",
        str(few),
        "--board",
        "chessboard:12x10,0.02",
        "--out",
        str(tmp_path / "r.yaml"),
    )
    assert done.returncode == 2 and "is in none of the 4 views" in done.stderr, done.stderr
    done = run_teleview(
        "calibrate",
        "fisheye",
        "--views",
        str(some),
        "--board",
        "chessboard:5x4,0.05",
        "--out",
        str(tmp_path / "r.yaml"),
    )
    assert done.returncode == 2 and "views of another board (check --board)" in done.stderr, done.stderr
    assert not (tmp_path / "r.yaml").exists()
