"""Kabsch/SVD pose from three points: exact to 1e-9 on random rigid transforms, the reflection case
turned into a rotation, degenerate input refused, and error statistics under pixel noise."""

from __future__ import annotations

import numpy as np
import pytest

from teleview.cell.pose import PoseError, homogeneous, in_tcp, kabsch, noise_stats, rotation_angle_deg


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def test_three_exact_points_give_the_transform_to_1e_9() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        r_true, t_true = random_rotation(rng), rng.uniform(-0.5, 0.5, 3)
        p_o = rng.uniform(-0.05, 0.05, (3, 3))
        r, t = kabsch(p_o, p_o @ r_true.T + t_true)
        assert np.max(np.abs(r - r_true)) < 1e-9 and np.max(np.abs(t - t_true)) < 1e-9
        assert np.linalg.det(r) == pytest.approx(1.0)


def test_the_reflection_case_gives_a_proper_rotation() -> None:
    p_o = np.array([[0.0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]])
    mirrored = p_o * np.array([1.0, -1.0, 1.0])  # no rotation maps these onto each other exactly
    r, _ = kabsch(p_o, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0) and np.allclose(r @ r.T, np.eye(3))


def test_degenerate_points_are_refused() -> None:
    with pytest.raises(PoseError, match="collinear"):
        kabsch(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]))
    with pytest.raises(PoseError, match="N >= 3"):
        kabsch(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(PoseError, match="finite"):
        kabsch(np.full((3, 3), np.nan), np.zeros((3, 3)))


def test_the_tcp_frame_is_the_camera_mount_times_the_camera_pose() -> None:
    t_c = homogeneous(np.eye(3), np.array([0.0, 0.0, 0.4]))
    mount = homogeneous(np.eye(3), np.array([0.0, 0.05, 0.1]))  # (3.21): axes aligned, offset only
    assert np.allclose(in_tcp(t_c, mount)[:3, 3], [0.0, 0.05, 0.5])


def test_pixel_noise_error_statistics() -> None:
    rng = np.random.default_rng(3)
    r_true, t_true = random_rotation(rng), np.array([0.01, -0.02, 0.03])
    p_o = np.array([[-0.03, -0.02, 0.4], [0.03, -0.02, 0.4], [0.0, 0.03, 0.4]])
    focal_px = 6.0 / 3.75e-3  # 6 mm lens, 3.75 µm pixels (the seed's Fig. 3.9)
    quiet = noise_stats(p_o, r_true, t_true, depth_m=0.4, focal_px=focal_px, baseline_m=0.06, pixel_sigma=0.1)
    loud = noise_stats(p_o, r_true, t_true, depth_m=0.4, focal_px=focal_px, baseline_m=0.06, pixel_sigma=1.0)
    assert quiet.trials == 1000 and 0 < quiet.rotation_deg_mean < loud.rotation_deg_mean
    assert quiet.translation_mm_p95 < loud.translation_mm_p95
    assert loud.rotation_deg_p95 < 10 and rotation_angle_deg(np.eye(3)) == 0.0
