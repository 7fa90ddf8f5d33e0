from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from teleview.common.cameras import (
    DualFisheye,
    KannalaBrandt,
    ZoomOutOfRange,
    ZoomPinhole,
    ZoomStep,
    insta360_air_lens,
    pinhole_rays,
    scale_intrinsics,
)

LENS = KannalaBrandt(
    fx=456.6, fy=455.9, cx=751.2, cy=752.8, k=(-0.02, 0.004, -0.001, 0.0002), max_theta_deg=95
)


def random_rays(n: int, max_theta_deg: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0, math.radians(max_theta_deg), n)
    phi = rng.uniform(-math.pi, math.pi, n)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)


def test_fisheye_projection_matches_cv2_fisheye() -> None:
    rays = random_rays(2000, 85.0) * np.random.default_rng(1).uniform(0.5, 20, (2000, 1))
    ours, _ = LENS.project(rays)
    theirs, _ = cv2.fisheye.projectPoints(
        rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), LENS.matrix, LENS.distortion
    )
    assert np.max(np.abs(ours - theirs.reshape(-1, 2))) < 1e-6


def test_fisheye_unprojection_matches_cv2_fisheye() -> None:
    rays = random_rays(2000, 85.0, seed=2)
    pixels, _ = LENS.project(rays)
    back, valid = LENS.unproject(pixels)
    assert valid.all()
    # Through cv2's projection, our unprojected rays land on the same pixels...
    again, _ = cv2.fisheye.projectPoints(
        back.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), LENS.matrix, LENS.distortion
    )
    assert np.max(np.abs(again.reshape(-1, 2) - pixels)) < 1e-6
    # ...and cv2's own unprojection (normalised x/z, y/z) agrees with ours.
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    norm = cv2.fisheye.undistortPoints(
        pixels.reshape(-1, 1, 2), LENS.matrix, LENS.distortion, criteria=criteria
    ).reshape(-1, 2)
    ours = back[:, :2] / back[:, 2:]
    assert np.max(np.abs(norm - ours) * LENS.fx) < 1e-6


def test_fisheye_round_trip_beyond_ninety_degrees() -> None:
    rays = random_rays(500, 95.0, seed=3)
    pixels, valid = LENS.project(rays)
    assert valid[np.hypot(pixels[:, 0] - LENS.cx, pixels[:, 1] - LENS.cy) < 750].all()
    back, ok = LENS.unproject(pixels)
    assert ok.all()
    assert np.max(np.abs(back - rays)) < 1e-9


def test_fisheye_refuses_non_monotonic_distortion() -> None:
    with pytest.raises(ValueError, match="not monotonic"):
        KannalaBrandt(fx=400, fy=400, cx=750, cy=750, k=(-0.5, 0.0, 0.0, 0.0), max_theta_deg=95)


def test_dual_fisheye_covers_the_sphere() -> None:
    lens = insta360_air_lens()
    dual = DualFisheye(front=lens, back=lens)
    assert (dual.width, dual.height) == (3008, 1504)
    rng = np.random.default_rng(4)
    rays = rng.normal(size=(5000, 3))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    pixels, valid, which = dual.project(rays)
    assert valid.all()
    assert np.array_equal(which == 1, rays[:, 2] < 0)
    assert np.all((pixels[:, 0] >= 1504) == (which == 1))
    back, ok = dual.unproject(pixels)
    assert ok.all()
    assert np.max(np.abs(back - rays)) < 1e-9
    # The front lens's centre looks along +z, the back lens's along -z.
    centre_back, _ = dual.unproject(np.array([[1504 + 751.5, 751.5]]))
    assert np.allclose(centre_back, [[0, 0, -1]])
    # Rays all ahead (the front lens alone, the back one skipped) project as they do among the others.
    ahead = rays[:, 2] >= 0
    only, only_valid, only_which = dual.project(rays[ahead])
    assert np.array_equal(only, pixels[ahead]) and only_valid.all() and not only_which.any()


def test_scaled_fisheye_sees_the_same_rays() -> None:
    half = LENS.scaled(0.5)
    rays = random_rays(100, 90, seed=5)
    full_px, _ = LENS.project(rays)
    half_px, _ = half.project(rays)
    assert np.allclose((full_px + 0.5) * 0.5 - 0.5, half_px)


def test_zoom_pinhole_intrinsics_from_focal_length_and_pixel_size() -> None:
    cam = ZoomPinhole()
    k = cam.intrinsics(5.0)
    assert k[0, 0] == pytest.approx(5e-3 / 3e-6)
    assert (k[0, 2], k[1, 2]) == (959.5, 539.5)
    assert cam.hfov_deg(5.0) == pytest.approx(59.88, abs=0.01)
    assert cam.hfov_deg(50.0) == pytest.approx(6.59, abs=0.01)
    for bad in (4.9, 50.1, float("nan")):
        with pytest.raises(ZoomOutOfRange, match="outside the lens range"):
            cam.intrinsics(bad)


def test_scaled_intrinsics_image_the_same_ray_consistently() -> None:
    cam = ZoomPinhole()
    k = cam.intrinsics(10.0)
    k_half = cam.intrinsics(10.0, (960, 540))
    assert np.allclose(k_half, scale_intrinsics(k, 0.5, 0.5))
    ray = pinhole_rays(k, np.array([[100.0, 900.0]]))[0]
    u_half = (k_half @ ray)[:2]
    assert np.allclose(u_half, (np.array([100.0, 900.0]) + 0.5) * 0.5 - 0.5)


def test_a_calibrated_zoom_table_gives_a_monotone_focal_length_and_the_principal_points_drift() -> None:
    steps = (
        ZoomStep(5.0, 1670.0, 1671.0, 958.0, 540.0),
        ZoomStep(20.0, 6660.0, 6662.0, 962.0, 536.0),
        ZoomStep(50.0, 16700.0, 16702.0, 966.0, 532.0),
    )
    model = ZoomPinhole(steps=steps)
    focal = [model.focal_px(z) for z in np.linspace(5.0, 50.0, 91)]
    assert all(b > a for a, b in itertools.pairwise(focal))
    assert model.focal_px(20.0) == pytest.approx(6660.0)
    k = model.intrinsics(12.5)
    assert k[0, 2] == pytest.approx(960.0) and k[1, 2] == pytest.approx(538.0)  # halfway between steps
    half = model.intrinsics(20.0, (960, 540))
    assert half[0, 0] == pytest.approx(3330.0) and half[1, 1] == pytest.approx(3331.0)
    with pytest.raises(ValueError, match="two or more, increasing"):
        ZoomPinhole(steps=(steps[1], steps[0]))


def test_a_tilted_back_lens_unprojects_and_projects_the_same_rays() -> None:
    lens = insta360_air_lens()
    tilted = DualFisheye(front=lens, back=lens, back_tilt_deg=(0.4, -0.6, 0.2))
    pixels = np.array([[2255.5, 751.5], [2000.0, 600.0], [2600.0, 1000.0], [700.0, 700.0]])
    rays, ok = tilted.unproject(pixels)
    assert ok.all()
    back, _, which = tilted.project(rays)
    assert np.allclose(back, pixels, atol=1e-6) and which.tolist() == [1, 1, 1, 0]
    straight = DualFisheye(front=lens, back=lens)
    angle = np.degrees(np.arccos(np.clip(np.sum(rays[0] * straight.unproject(pixels[:1])[0][0]), -1, 1)))
    assert angle == pytest.approx(math.hypot(0.4, 0.6), abs=1e-4)  # the back lens's axis: the tilt off it
