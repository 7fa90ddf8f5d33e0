"""Stereo on the simulated cell: the seed's experiment of 5 mm steps at about 400 mm, depth (3.9) and its
resolution (3.10), two disparity ranges combined (3.13), and the ``teleview stereo disparity`` tool."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from teleview.cell.sim_cell import FOCAL_PX, render_pair, texture
from teleview.cell.stereo import (
    Calibration,
    combine,
    depth_m,
    depth_resolution_m,
    disparity,
)
from teleview.common.config import ConfigError

BASELINE = 0.03


def centre_depth(z: float, tex: np.ndarray) -> float:
    left, right = render_pair(tex, depth_m=z, baseline_m=BASELINE)
    d = disparity(left, right, ranges=((64, 64), (32, 128)))
    patch = d[200:280, 280:360]
    return float(np.nanmean(depth_m(patch, baseline_m=BASELINE, focal_px=FOCAL_PX)))


def test_five_mm_steps_at_400_mm_are_measured_within_a_millimetre() -> None:
    tex = texture()
    depths = [centre_depth(0.400 + 0.005 * i, tex) for i in range(5)]
    steps = np.diff(depths)
    error_mm = float(np.mean(np.abs(steps - 0.005)) * 1000)
    print(f"measured steps, mm: {np.round(steps * 1000, 2)}; mean error {error_mm:.2f} mm")
    assert error_mm <= 1.0
    assert abs(depths[0] - 0.400) < 0.005


def test_depth_and_its_resolution() -> None:
    assert float(
        depth_m(np.array([120.0], np.float32), baseline_m=BASELINE, focal_px=FOCAL_PX)[0]
    ) == pytest.approx(0.4)
    # One pixel of disparity at 400 mm with B = 30 mm, f = 1600 px: 3.3 mm (3.10).
    assert depth_resolution_m(0.4, baseline_m=BASELINE, focal_px=FOCAL_PX) == pytest.approx(
        0.4**2 / (0.03 * 1600)
    )


def test_a_second_range_fills_what_the_first_missed() -> None:
    d1 = np.array([[0, 5, 0]], np.float32)
    d2 = np.array([[7, 9, 0]], np.float32)
    assert combine(d1, d2).tolist() == [[7, 5, 0]]


def test_stereo_disparity_tool_writes_float32_with_nan(tmp_path: Path) -> None:
    left, right = render_pair(texture(), depth_m=0.4, baseline_m=BASELINE)
    cv2.imwrite(str(tmp_path / "l.png"), left)
    cv2.imwrite(str(tmp_path / "r.png"), right)
    run = [
        sys.executable,
        "-m",
        "teleview.common.cli",
        "stereo",
        "disparity",
        str(tmp_path / "l.png"),
        str(tmp_path / "r.png"),
        "--out",
        str(tmp_path / "d.npy"),
        "--ranges",
        "64:64",
        "32:128",
    ]
    subprocess.run(run, check=True, capture_output=True, timeout=60)
    d = np.load(tmp_path / "d.npy")
    assert d.dtype == np.float32 and d.shape == (480, 640) and np.isnan(d).any()
    assert abs(float(np.nanmedian(d[200:280, 280:360])) - 120.0) < 0.5
    # With an (identity) calibration the pair is rectified first.
    cal = {
        "k1": [[FOCAL_PX, 0, 319.5], [0, FOCAL_PX, 239.5], [0, 0, 1]],
        "k2": [[FOCAL_PX, 0, 319.5], [0, FOCAL_PX, 239.5], [0, 0, 1]],
        "t": [-BASELINE, 0, 0],
        "size": [640, 480],
    }
    (tmp_path / "cal.yaml").write_text(yaml.safe_dump(cal))
    subprocess.run([*run, "--calib", str(tmp_path / "cal.yaml")], check=True, capture_output=True, timeout=60)
    assert abs(float(np.nanmedian(np.load(tmp_path / "d.npy")[200:280, 280:360])) - 120.0) < 1.0
    bad = subprocess.run(
        [*run[:5], str(tmp_path / "nope.png"), *run[6:]],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "nope.png" in bad.stderr
    (tmp_path / "bad.yaml").write_text("k1: 3\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: k1: Expected `array`, got `int`"):
        Calibration.load(tmp_path / "bad.yaml")
    (tmp_path / "bad.yaml").write_text(
        "k1: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nk2: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n"
    )
    with pytest.raises(ConfigError, match=r"bad\.yaml: \(top level\): Object missing required field `t`"):
        Calibration.load(tmp_path / "bad.yaml")
