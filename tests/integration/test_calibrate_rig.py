"""The whole rig calibrated as a user runs it, against the simulated rig's known truth: both omni lenses
(``calibrate fisheye``), the PTZ over zoom (``calibrate ptz``), the omni camera's rotation, offset and
back-lens tilt (``calibrate extrinsics``); then ``eval prediction`` with the calibrated rig scored
against the true cameras. Bad input named, and no rig file half-written."""

from __future__ import annotations

import itertools
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from teleview.common.rig import load_rig
from teleview.harness.processes import run_teleview

#: The cameras as they really are: the omni turned and moved from the drawing's, its back lens tilted.
TRUTH = """\
omni:
  ypr_deg: [1.5, -0.8, 0.6]
  back_tilt_deg: [0.3, -0.5, 0.2]
  t_bo_m: [-0.262, -0.015, -0.149]
"""
ZOOMS = (5.0, 8.0, 50.0)


def _ok(*args: str) -> str:
    done = run_teleview(*args, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Views of the true rig captured, then the nominal rig calibrated from them step by step."""
    d = tmp_path_factory.mktemp("rig")
    truth = d / "truth.yaml"
    truth.write_text(TRUTH)
    capture = ("calibrate", "capture", "--sim", "--config", str(truth))
    _ok(*capture, "--views", "20", "--out", str(d / "front"))
    _ok(*capture, "--lens", "back", "--views", "20", "--seed", "1", "--out", str(d / "back"))
    _ok(*capture, "--camera", "ptz", "--zooms", ",".join(f"{z:g}" for z in ZOOMS), "--views", "20",
        "--out", str(d / "ptz"))  # fmt: skip
    _ok(*capture, "--camera", "rig", "--views", "10", "--out", str(d / "placements"))
    rig = d / "calibrated.yaml"
    _ok("calibrate", "fisheye", "--views", str(d / "front"), "--out", str(rig))
    _ok(
        "calibrate",
        "fisheye",
        "--views",
        str(d / "back"),
        "--lens",
        "back",
        "--config",
        str(rig),
        "--out",
        str(rig),
    )
    ptz = _ok("calibrate", "ptz", "--views", str(d / "ptz"), "--config", str(rig), "--out", str(rig),
              "--residuals", str(d / "ptz.png"))  # fmt: skip
    extrinsics = _ok("calibrate", "extrinsics", "--views", str(d / "placements"), "--config", str(rig),
                     "--out", str(rig), "--residuals", str(d / "omni.png"))  # fmt: skip
    (d / "ptz.txt").write_text(ptz)
    (d / "extrinsics.txt").write_text(extrinsics)
    return {"dir": d, "truth": truth, "rig": rig}


def test_ptz_focal_length_within_half_a_percent_at_every_zoom(calibrated: dict[str, Path]) -> None:
    truth = json.loads((calibrated["dir"] / "ptz" / "capture.json").read_text())["truth"]
    table = load_rig(calibrated["rig"]).ptz.zoom_table
    assert [s.zoom_mm for s in table] == list(ZOOMS)
    for step in table:
        true = truth[f"{step.zoom_mm:g}"]
        assert abs(step.fx / true["fx"] - 1) < 0.005 and abs(step.fy / true["fy"] - 1) < 0.005, step
    model = load_rig(calibrated["rig"]).ptz.model()
    focal = [model.focal_px(z) for z in np.linspace(5, 50, 46)]
    assert all(b > a for a, b in itertools.pairwise(focal))  # monotone between the steps
    text = (calibrated["dir"] / "ptz.txt").read_text()
    assert "principal point drift over zoom" in text and "ptz_z50_000.png" in text
    assert (calibrated["dir"] / "ptz.png").stat().st_size > 1000


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, (float(np.trace(a.T @ b)) - 1) / 2)))


def test_omni_rotation_within_a_tenth_of_a_degree(calibrated: dict[str, Path]) -> None:
    truth, got = load_rig(calibrated["truth"]).omni, load_rig(calibrated["rig"]).omni
    assert load_rig(None).omni.ypr_deg == (0.0, 0.0, 0.0)  # the fit started a degree and more away
    assert _angle_deg(got.r_bo(), truth.r_bo()) < 0.1
    back = got.camera().r_back, truth.camera().r_back  # type: ignore[union-attr]
    assert _angle_deg(*back) < 0.1
    assert np.linalg.norm(got.t_bo() - truth.t_bo()) < 0.002
    header = calibrated["rig"].read_text().splitlines()
    assert [h.split(",")[0] for h in header[:4]] == [
        "# teleview calibrate fisheye", "# teleview calibrate fisheye",
        "# teleview calibrate ptz", "# teleview calibrate extrinsics",
    ]  # fmt: skip
    assert "placements" in (calibrated["dir"] / "extrinsics.txt").read_text()


def _predictive(*args: str) -> dict[str, float]:
    out = _ok(
        "eval", "prediction", "--delays", "1.0", "--rates", "30", "--no-translation", "--no-progress", *args
    )
    return {
        line.split()[0]: float(line.split("|")[1].split()[0]) for line in out.splitlines() if " 1.0 " in line
    }


def test_the_calibrated_rig_predicts_within_1_db_of_the_true_one(calibrated: dict[str, Path]) -> None:
    true = _predictive("--config", str(calibrated["truth"]))
    calibrated_scores = _predictive("--config", str(calibrated["rig"]), "--truth", str(calibrated["truth"]))
    nominal = _predictive("--truth", str(calibrated["truth"]))  # the drawing's rig, uncalibrated
    assert true.keys() == calibrated_scores.keys() and len(true) >= 3
    for case, db in true.items():
        assert calibrated_scores[case] > db - 1.0, (case, calibrated_scores[case], db)
    assert min(nominal.values()) < min(true.values()) - 3  # what the calibration is worth


def test_views_of_two_zooms_mixed_are_named(calibrated: dict[str, Path], tmp_path: Path) -> None:
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for name in [f"ptz_z5_{i:03d}.png" for i in range(12)] + [f"ptz_z8_{i:03d}.png" for i in range(8)]:
        shutil.copy(calibrated["dir"] / "ptz" / name, mixed / name)
    rig = tmp_path / "rig.yaml"
    done = run_teleview("calibrate", "ptz", "--views", str(mixed), "--zoom", "5", "--board",
                        "charuco:9x6,0.04,0.03", "--out", str(rig))  # fmt: skip
    assert done.returncode == 2 and "views from two different zooms are mixed" in done.stderr, done.stderr
    assert "ptz_z8_" in done.stderr and not rig.exists()


def test_a_rig_file_that_does_not_match_the_views_is_named(
    calibrated: dict[str, Path], tmp_path: Path
) -> None:
    other = tmp_path / "other.yaml"
    other.write_text("ptz: {width: 1280, height: 720}\n")
    done = run_teleview("calibrate", "ptz", "--views", str(calibrated["dir"] / "ptz"), "--config", str(other),
                        "--out", str(other))  # fmt: skip
    assert done.returncode == 2 and "the rig's PTZ 1280x720" in done.stderr, done.stderr
    assert other.read_text() == "ptz: {width: 1280, height: 720}\n"  # untouched
    done = run_teleview("calibrate", "extrinsics", "--views", str(calibrated["dir"] / "ptz"),
                        "--out", str(tmp_path / "r.yaml"))  # fmt: skip
    assert done.returncode == 2 and "views of ptz (capture.json), not of rig" in done.stderr, done.stderr


def test_too_few_views_at_a_zoom_step_are_named(tmp_path: Path) -> None:
    few = tmp_path / "few"
    _ok(
        "calibrate",
        "capture",
        "--sim",
        "--camera",
        "ptz",
        "--zooms",
        "5,10",
        "--views",
        "4",
        "--out",
        str(few),
    )
    done = run_teleview("calibrate", "ptz", "--views", str(few), "--out", str(tmp_path / "r.yaml"))
    assert done.returncode == 2 and "zoom 5: 4 views with the board found; at least 8" in done.stderr, (
        done.stderr
    )
    assert not (tmp_path / "r.yaml").exists()
