"""The image front end on the simulated cell: from a stereo pair to the TCP pose, against the pose the arm
really had; the three-point rule, the teaching stage, and the reasons given when no pose follows."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from teleview.cell.camera.base import side_by_side, split
from teleview.cell.features import FeatureError
from teleview.cell.pose import pose_distance, pose_matrix, pose_vector
from teleview.cell.sim_cell import SimCell
from teleview.cell.stereo import Calibration, Intrinsics, Rectifier
from teleview.cell.vision import (
    JumpGate,
    StereoVision,
    Taught,
    TeachError,
    disparity_ranges,
    locate,
    teach,
)
from teleview.common.config import ConfigError

GOAL = np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0])
CENTRE = (640, 480)  # the target, seen from the goal


@pytest.fixture(scope="module")
def cell() -> SimCell:
    return SimCell()


def geometry(cell: SimCell) -> Intrinsics:
    return Intrinsics.ideal(cell.size, focal_px=cell.focal_px, baseline_m=cell.baseline_m)


def vision_for(cell: SimCell) -> StereoVision:
    cell.brightness = 1.0
    rec, _, points = teach(*cell.render(GOAL), CENTRE, geometry(cell))
    return StereoVision(Taught(rec, points, GOAL), geometry(cell), mount=cell.mount, desired_tcp=GOAL)


def errors(measured: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Position error (mm) and rotation error (degrees) of a measured TCP pose."""
    return pose_distance(measured, truth)


POSES = {
    "the servo test's start: 100 mm, 15 deg": [0.4, 0.1, 0.4, 0, 0, np.radians(15)],
    "tilted 6 deg about x and y, nearer": [0.32, 0.12, 0.35, 0.1, -0.1, 0.2],
    "100 mm further": [0.3, 0.1, 0.3, 0, 0, 0],
    "at 370 mm (130 px of disparity)": [0.3, 0.1, 0.43, 0, 0, 0],
    "100 mm nearer (the target fills 61000 px)": [0.3, 0.1, 0.5, 0, 0, 0],
    "tilted 8.6 deg about x": [0.3, 0.1, 0.3, 0.15, 0, 0],
    "at the goal": list(GOAL),
}


@pytest.mark.parametrize("name", list(POSES))
@pytest.mark.parametrize("light", [1.0, 0.5, 1.6])
def test_the_pose_from_a_pair_is_the_arm_pose(cell: SimCell, name: str, light: float) -> None:
    vision = vision_for(cell)
    cell.brightness = light
    truth = np.array(POSES[name])
    found = vision.measure(*cell.render(truth))
    assert found.pose is not None, found.reason
    mm, deg = errors(found.pose, truth)
    print(f"{name}, light x{light}: {mm:.2f} mm, {deg:.3f} deg off the arm's pose")
    # Tilt comes from a fraction of a pixel of disparity across a 60 mm target at 400 mm with B = 30 mm;
    # its error moves the implied TCP by the lever to the target (0.37° at 500 mm in half light: 3.4 mm).
    assert mm < 4.0 and deg < 0.4
    assert (vision.recogniser.corrections > 0) == (light != 1.0)  # the light changed: online correction


def test_the_taught_view_gives_the_goal_and_repeats(cell: SimCell) -> None:
    vision = vision_for(cell)
    poses = [vision.measure(*cell.render(GOAL)).pose for _ in range(5)]
    assert all(p is not None for p in poses)
    worst = max(errors(p, GOAL) for p in poses if p is not None)
    print(f"at the goal, five pairs: worst {worst[0]:.2f} mm, {worst[1]:.3f} deg")
    assert worst[0] < 1.0 and worst[1] < 0.15


def test_the_rule_picks_the_same_physical_points(cell: SimCell) -> None:
    """Points from two views, mapped into the base frame by the cameras' true poses, coincide."""
    cell.brightness = 1.0
    mask_rec, _, _ = teach(*cell.render(GOAL), CENTRE, geometry(cell))
    in_base = []
    for pose in (GOAL, np.array(POSES["tilted 6 deg about x and y, nearer"])):
        left, right = cell.render(pose)
        mask = mask_rec.find(left)
        assert mask is not None
        found = locate(left, right, mask, geometry(cell))
        cam = cell.camera_poses(pose)[0]
        in_base.append(found.points @ cam[:3, :3].T + cam[:3, 3])
        assert abs(found.area_m2 * 1e6 - 60 * 36) < 150  # the outline on the target, less the edge band
    gap_mm = np.linalg.norm(in_base[0] - in_base[1], axis=1) * 1000
    print(f"the same points from two views: {np.round(gap_mm, 2)} mm apart")
    assert np.all(gap_mm < 1.0)
    centre = in_base[0][0]
    assert np.allclose(centre[:2], cell.target_xy, atol=0.001) and abs(centre[2] - cell.panel_z) < 0.002


def test_no_pose_says_why(cell: SimCell) -> None:
    vision = vision_for(cell)
    cell.brightness = 0.05  # the lens covered
    covered = vision.measure(*cell.render(GOAL))
    assert covered.pose is None and covered.reason == "target not found"
    cell.brightness = 1.0
    away = vision.measure(*cell.render(np.array([0.6, 0.1, 0.4, 0, 0, 0])))  # target out of view
    assert away.pose is None and away.reason == "target not found"
    small = SimCell(size=(640, 480), focal_px=800.0)
    other = vision.measure(*small.render(GOAL))
    assert other.pose is None and other.reason == "the pair is 640x480 per camera, taught at 1280x960"


def test_a_target_without_a_long_axis_is_refused() -> None:
    square = SimCell(target_mm=(40.0, 40.0), noise=0.0)
    left, right = square.render(GOAL)
    _, mask, _ = teach(left, None, CENTRE, None)
    with pytest.raises(FeatureError, match="no long axis"):
        locate(left, right, mask, geometry(square))
    with pytest.raises(TeachError, match="no feature points: the target has no long axis"):
        teach(left, right, CENTRE, geometry(square))


def test_teaching_errors_name_the_input(cell: SimCell) -> None:
    left, right = cell.render(GOAL)
    with pytest.raises(TeachError, match="outside the 1280x960 image"):
        teach(left, right, (2000, 10), geometry(cell))
    with pytest.raises(TeachError, match="no segment closed by edges contains pixel 5,5"):
        teach(left, right, (5, 5), geometry(cell))
    with pytest.raises(TeachError, match="no desired_points"):
        rec, _, _ = teach(left, None, CENTRE, None)
        StereoVision(Taught(rec, None, None), geometry(cell), mount=cell.mount, desired_tcp=GOAL)


def test_a_teach_file_round_trips_and_bad_ones_are_named(cell: SimCell, tmp_path: Path) -> None:
    rec, _, points = teach(*cell.render(GOAL), CENTRE, geometry(cell))
    assert points is not None
    path = tmp_path / "teach.yaml"
    rec.save(path, desired_points=points.tolist(), desired_tcp=GOAL.tolist(), image_size=[1280, 960])
    taught = Taught.load(path)
    assert np.allclose(taught.desired_points, points) and np.allclose(taught.desired_tcp, GOAL)
    assert taught.image_size == (1280, 960)
    body = yaml.safe_load(path.read_text())
    body["desired_points"] = [[0, 0], [1, 2]]
    path.write_text(yaml.safe_dump(body))
    with pytest.raises(ConfigError, match=r"teach\.yaml: desired_points: Expected `array` of length 3"):
        Taught.load(path)
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot read"):
        Taught.load(path.parent / "missing.yaml")


def test_pose_vectors_and_matrices_are_inverse() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        v = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-2, 2, 3)])
        assert np.allclose(pose_vector(pose_matrix(v)), v, atol=1e-9)


def looking_at_the_target(cell: SimCell, about: str, deg: float, distance_m: float = 0.4) -> np.ndarray:
    """The TCP pose that puts the left camera ``distance_m`` from the target's centre, looking at it,
    turned ``deg`` about the base x or y axis (an orbit: the target stays in view)."""
    axis = {"x": [1.0, 0.0, 0.0], "y": [0.0, 1.0, 0.0]}[about]
    turn = pose_matrix(np.array([0, 0, 0, *(np.radians(deg) * np.array(axis))]))[:3, :3]
    target = np.array([*cell.target_xy, cell.panel_z])
    camera = np.eye(4)
    camera[:3, :3] = turn
    camera[:3, 3] = target - distance_m * turn[:, 2]
    return pose_vector(camera @ np.linalg.inv(cell.mount))


@pytest.mark.parametrize(("about", "deg"), [("x", 55), ("x", -55), ("y", 55), ("y", -55)])
def test_the_target_is_recognised_on_the_cell_over_rotations(cell: SimCell, about: str, deg: float) -> None:
    """Table 6.1's range, on the simulated cell: the arm orbits the target by ±55° about x and y."""
    vision = vision_for(cell)
    left, _ = cell.render(looking_at_the_target(cell, about, deg))
    mask = vision.recogniser.find(left)
    assert mask is not None
    ys, xs = np.nonzero(mask)
    # Foreshortened to cos 55° = 0.57 of its area, and still centred where the camera looks.
    assert abs(xs.mean() - CENTRE[0]) < 30 and abs(ys.mean() - CENTRE[1]) < 30
    assert 0.4 < mask.sum() / 33400 < 0.75


def test_five_mm_steps_at_400_mm_on_the_cell(cell: SimCell) -> None:
    """The seed's depth experiment on the eye-in-hand pair: the arm steps 5 mm at a time from 400 mm."""
    vision = vision_for(cell)
    depths = []
    for i in range(5):
        tcp = GOAL - np.array([0, 0, 0.005 * i, 0, 0, 0])
        left, right = cell.render(tcp)
        mask = vision.recogniser.find(left)
        assert mask is not None
        found = locate(left, right, mask, geometry(cell))
        depths.append(found.plane.distance_m)
    steps = np.diff(depths)
    error_mm = float(np.mean(np.abs(steps - 0.005)) * 1000)
    print(f"on the cell: steps {np.round(steps * 1000, 3)} mm, mean error {error_mm:.3f} mm")
    assert error_mm <= 1.0


def test_the_disparity_ranges_follow_the_pair_and_a_wrong_geometry_is_named() -> None:
    seed = Intrinsics.ideal((1280, 960), focal_px=1600.0, baseline_m=0.03)
    binned = Intrinsics.ideal((640, 480), focal_px=800.0, baseline_m=0.03)
    assert disparity_ranges(seed) == ((64, 128), (128, 128))  # 250-750 mm, then 190-375 mm
    assert disparity_ranges(binned) == ((32, 64), (64, 64))
    # The 2x2-binned camera measures as well, with its own ranges ...
    cell = SimCell(size=(640, 480), focal_px=800.0)
    rec, _, points = teach(*cell.render(GOAL), (320, 240), binned)
    vision = StereoVision(Taught(rec, points, GOAL, (640, 480)), binned, mount=cell.mount, desired_tcp=GOAL)
    start = np.array(POSES["the servo test's start: 100 mm, 15 deg"])
    found = vision.measure(*cell.render(start))
    assert found.pose is not None, found.reason
    mm, deg = errors(found.pose, start)
    print(f"binned 640x480: {mm:.2f} mm, {deg:.3f} deg off")
    assert mm < 4.0 and deg < 0.4
    # ... and told it is the full-resolution camera, the target is outside the ranges: said so, not guessed.
    wrong = Intrinsics.ideal((640, 480), focal_px=1600.0, baseline_m=0.03)
    with pytest.raises(TeachError, match="is it within the disparity ranges"):
        teach(*cell.render(GOAL), (320, 240), wrong)


def test_the_jump_gate_refuses_what_the_arm_cannot_do_and_follows_a_real_move() -> None:
    gate = JumpGate(speed_m_s=0.05, angular_rad_s=0.3)
    second = 1_000_000_000
    assert gate.admit(GOAL, 0) is None
    near = GOAL + np.array([0.005, 0, 0, 0, 0, 0])
    assert gate.admit(near, second // 10) is None  # 5 mm in 0.1 s: within 2 x 5 mm + 10 mm
    wild = GOAL + np.array([0.2, 0, 0, 0, 0, 0])
    why = gate.admit(wild, 2 * second // 10)
    assert why is not None and why.startswith("the pose jumped 195 mm")
    assert gate.admit(wild + np.array([0.001, 0, 0, 0, 0, 0]), 3 * second // 10) is None  # it stays: taken
    turned = wild + np.array([0, 0, 0, 0, 0, np.radians(20)])
    assert "20.0°" in (gate.admit(turned, 4 * second // 10) or "")


def test_a_calibrated_pair_is_rectified_before_measuring(cell: SimCell) -> None:
    """With a calibration (here the simulated pair's own: rectified already, right camera 30 mm along x)
    the pairs go through the rectifier and its focal length and principal point."""
    k = np.array([[cell.focal_px, 0, 639.5], [0, cell.focal_px, 479.5], [0, 0, 1.0]])
    zero = np.zeros(5)
    cal = Calibration(k1=k, d1=zero, k2=k, d2=zero, r=np.eye(3), t=np.array([-0.03, 0, 0]), size=cell.size)
    rectifier = Rectifier(cal)
    assert rectifier.intrinsics == Intrinsics(cell.focal_px, 639.5, 479.5, 0.03)
    cell.brightness = 1.0
    rec, _, points = teach(*cell.render(GOAL), CENTRE, rectifier)
    vision = StereoVision(Taught(rec, points, GOAL), rectifier, mount=cell.mount, desired_tcp=GOAL)
    start = np.array(POSES["the servo test's start: 100 mm, 15 deg"])
    found = vision.measure(*cell.render(start))
    assert found.pose is not None, found.reason
    mm, deg = errors(found.pose, start)
    assert mm < 2.0 and deg < 0.25


@pytest.mark.parametrize("light", [0.45, 0.6, 1.6])
def test_through_jpeg_in_dim_and_bright_light(cell: SimCell, light: float) -> None:
    """As the pairs travel (JPEG, quality 90): JPEG's chroma error and a dim scene's weak edges once made
    the target vanish (the spread of a flat channel, the outline's left edge)."""
    vision = vision_for(cell)
    cell.brightness = light
    rng = np.random.default_rng(3)
    found, worst = 0, (0.0, 0.0)
    for _ in range(15):
        truth = GOAL + np.concatenate([rng.uniform(-0.05, 0.05, 3), np.radians(rng.uniform(-5, 5, 3))])
        ok, jpeg = cv2.imencode(".jpg", side_by_side(*cell.render(truth)), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        got = vision.measure(*split(np.asarray(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), np.uint8)))
        if got.pose is not None:
            found += 1
            worst = max(worst, errors(got.pose, truth))
    print(
        f"JPEG, light x{light}: {found} of 15 pairs gave a pose; worst {worst[0]:.2f} mm, {worst[1]:.3f} deg"
    )
    assert found >= 13 and worst[0] < 5.0 and worst[1] < 0.6
