"""Perception on the simulated cell: the taught target is recognised in bright and dark light (with the
online correction, as the seed's experiment) and tilted up to ±55° about x and y (Table 6.1's range),
and another object of a different colour is not taken for it."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.cell.perception import Descriptor, Recogniser, segments
from teleview.common.config import ConfigError

SIZE = (640, 480)


def target_patch() -> np.ndarray:
    """A 200x200 target with a two-colour pattern (textured, as block matching needs)."""
    patch = np.zeros((200, 200, 3), np.uint8)
    patch[:] = (40, 90, 200)  # BGR: orange-red
    rng = np.random.default_rng(2)
    for _ in range(60):
        x, y = rng.integers(0, 190, 2)
        cv2.circle(patch, (int(x), int(y)), 6, (30, 160, 230), -1)
    return patch


def scene(
    tilt_x_deg: float = 0.0, tilt_y_deg: float = 0.0, light: float = 1.0, decoy: bool = True
) -> np.ndarray:
    """The patch on a plane 0.4 m ahead, tilted, seen by a 1600 px camera; grey table; a blue decoy."""
    img = np.full((SIZE[1], SIZE[0], 3), 110, np.uint8)
    if decoy:
        cv2.rectangle(img, (30, 30), (130, 130), (200, 80, 40), -1)
    f, z, half = 1600.0, 0.4, 0.025  # a 50 mm patch
    ax, ay = math.radians(tilt_x_deg), math.radians(tilt_y_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    corners = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]]) @ (ry @ rx).T
    corners[:, 2] += z
    dst = np.stack([f * corners[:, 0] / corners[:, 2] + 380, f * corners[:, 1] / corners[:, 2] + 260], axis=1)
    h = cv2.getPerspectiveTransform(
        np.float32([[0, 0], [199, 0], [199, 199], [0, 199]]), dst.astype(np.float32)
    )
    warped = cv2.warpPerspective(target_patch(), h, SIZE)
    inside = cv2.warpPerspective(np.full((200, 200), 255, np.uint8), h, SIZE) > 128
    img[inside] = warped[inside]
    return np.clip(img.astype(np.float32) * light, 0, 255).astype(np.uint8)


def taught() -> Recogniser:
    img = scene()
    mask = next(m for m in segments(img) if m[260, 380])  # the operator points at the target
    return Recogniser(Descriptor.of(img, mask))


def centre(mask: np.ndarray) -> tuple[float, float]:
    ys, xs = np.nonzero(mask)
    return float(xs.mean()), float(ys.mean())


@pytest.mark.parametrize(("tx", "ty"), [(0, 0), (55, 0), (-55, 0), (0, 55), (0, -55), (40, -40)])
def test_the_target_is_recognised_over_rotations(tx: float, ty: float) -> None:
    found = taught().find(scene(tx, ty))
    assert found is not None
    x, y = centre(found)
    assert abs(x - 380) < 25 and abs(y - 260) < 25  # the patch, not the decoy at (80, 80)


@pytest.mark.parametrize("light", [0.45, 1.6])
def test_bright_and_dark_light_need_the_online_correction(light: float) -> None:
    r = taught()
    img = scene(light=light)
    plain = Recogniser(r.reference, r.t_color, t_sigma=0.0)  # no correction possible
    assert plain.find(img) is None  # the intensity alone no longer matches
    found = r.find(img)
    assert found is not None and abs(centre(found)[0] - 380) < 25
    ratio = r.reference.intensity / taught().reference.intensity  # follows the light (clipped when bright)
    assert r.corrections == 1 and (ratio < 0.6 if light < 1 else ratio > 1.2)
    assert r.find(img) is not None and r.corrections == 1  # the corrected reference now matches directly


def test_the_teaching_stage_round_trips_through_yaml(tmp_path: Path) -> None:
    r = taught()
    r.save(tmp_path / "teach.yaml", desired_points=[[0.0, 0.0, 0.4], [0.02, 0.0, 0.4], [0.0, 0.02, 0.4]])
    back = Recogniser.load(tmp_path / "teach.yaml")
    assert back.reference == r.reference
    (tmp_path / "bad.yaml").write_text("t_color: 0.1\n")
    with pytest.raises(
        ConfigError, match=r"bad\.yaml: \(top level\): Object missing required field `intensity`"
    ):
        Recogniser.load(tmp_path / "bad.yaml")


def test_teach_command_stores_the_target_and_names_bad_input(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "scene.png"), scene())
    run = [sys.executable, "-m", "teleview.common.cli", "servo", "teach", str(tmp_path / "scene.png")]
    out = subprocess.run(
        [
            *run,
            "--at",
            "380,260",
            "--out",
            str(tmp_path / "t.yaml"),
            "--points",
            "0,0,0.4;0.02,0,0.4;0,0.02,0.4",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert "taught: intensity" in out.stdout
    rec = Recogniser.load(tmp_path / "t.yaml")
    assert rec.find(scene(30, 0)) is not None
    bad = subprocess.run(
        [*run, "--at", "5,5", "--out", str(tmp_path / "x.yaml")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert bad.returncode == 2 and "no segment closed by edges contains pixel 5,5" in bad.stderr
