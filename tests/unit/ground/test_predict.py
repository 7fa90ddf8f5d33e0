"""The prediction geometry against the exact renderer."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from teleview.common.geometry import optical_rotation, quat_from_euler
from teleview.common.grid import cell_box, cell_pixels, grid_points, upsample
from teleview.common.rig import RigConfig
from teleview.ground.predict import (
    InspectionPlane,
    apply_homography,
    border_distance,
    mixed_cells,
    ptz_homography,
)
from teleview.sim.render import render_ptz
from teleview.sim.world import World, default_world

SIZE = (960, 540)


def psnr_over(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    err = (a.astype(np.float64) - b.astype(np.float64))[mask]
    return 10 * math.log10(255.0**2 / float(np.mean(err**2)))


def overlap_mask(g: np.ndarray, size: tuple[int, int], margin: int = 3) -> np.ndarray:
    pixels = grid_points(size[0], size[1], 1)
    src, front = apply_homography(np.linalg.inv(g), pixels)
    return front & (border_distance(src, size[0], size[1]) > margin)


def q(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    return quat_from_euler(math.radians(yaw_deg), math.radians(pitch_deg), math.radians(roll_deg))


def test_homography_moves_a_render_to_the_render_at_the_new_attitude(world: World, rig: RigConfig) -> None:
    cam = rig.ptz.model()
    k = cam.intrinsics(8.0, SIZE)
    for qa, qb in [(q(0, 5), q(12, -3)), (q(-30, 10), q(-22, 18, 4)), (q(90, -20), q(75, -28))]:
        before = render_ptz(world, cam, qa, 8.0, size=SIZE)
        after = render_ptz(world, cam, qb, 8.0, size=SIZE)
        g = ptz_homography(k, optical_rotation(qb), optical_rotation(qa), k)
        warped = cv2.warpPerspective(before, g, SIZE)
        mask = overlap_mask(g, SIZE)
        assert mask.mean() > 0.3
        assert psnr_over(warped, after, mask) >= 35.0


def test_homography_with_a_zoom_change(world: World, rig: RigConfig) -> None:
    cam = rig.ptz.model()
    before = render_ptz(world, cam, q(0, 0), 6.0, size=SIZE)
    after = render_ptz(world, cam, q(3, 1), 12.0, size=SIZE)
    g = ptz_homography(
        cam.intrinsics(12.0, SIZE),
        optical_rotation(q(3, 1)),
        optical_rotation(q(0, 0)),
        cam.intrinsics(6.0, SIZE),
    )
    warped = cv2.warpPerspective(before, g, SIZE)
    mask = overlap_mask(g, SIZE)
    assert mask.mean() > 0.9  # zooming in: the old frame covers the new view
    assert psnr_over(warped, after, mask) >= 35.0


@pytest.mark.parametrize("plane_m", [3.0, 6.0])
def test_the_plane_induced_homography_moves_a_render_to_the_render_from_the_moved_centre(
    rig: RigConfig, plane_m: float
) -> None:
    """0.5 m of lateral drift (and a small pan) before a plane: the rotation alone leaves the shift on
    screen, the plane-induced homography takes it out (issue 31's warp, exact on the plane)."""
    world = default_world(plane_distance_m=plane_m)
    plane = InspectionPlane(distance_m=plane_m)
    cam = rig.ptz.model()
    k = cam.intrinsics(8.0, SIZE)
    qa, qb = q(0, 0), q(2, 1)
    ca, cb = np.zeros(3), np.array([0.0, 0.5, 0.1])
    before = render_ptz(world, cam, qa, 8.0, size=SIZE, centre=ca)
    after = render_ptz(world, cam, qb, 8.0, size=SIZE, centre=cb)
    ra, rb = optical_rotation(qa), optical_rotation(qb)
    moved = ptz_homography(k, rb, ra, k, centres=(ca, cb), plane=plane)
    still = ptz_homography(k, rb, ra, k)
    assert np.allclose(ptz_homography(k, rb, ra, k, centres=(ca, cb), plane=InspectionPlane()), still)
    scores = {}
    for name, g in (("translation", moved), ("rotation only", still)):
        mask = overlap_mask(g, SIZE)
        scores[name] = psnr_over(cv2.warpPerspective(before, g, SIZE), after, mask)
    print(f"plane at {plane_m:g} m, PSNR dB over the overlap:", {k: round(v, 1) for k, v in scores.items()})
    assert scores["translation"] >= 35.0 and scores["translation"] >= scores["rotation only"] + 6.0, scores
    with pytest.raises(ValueError, match="in front of the inspection plane"):
        ptz_homography(k, rb, ra, k, centres=(np.array([plane_m + 1, 0, 0]), cb), plane=plane)


def test_upsample_is_exact_for_affine_functions() -> None:
    width, height = 301, 177
    grid = grid_points(width, height, 16)
    coarse = (3.0 * grid[..., 0] - 2.0 * grid[..., 1] + 5.0).astype(np.float32)
    full = upsample(coarse, width, height)
    px = grid_points(width, height, 1)
    expected = 3.0 * px[..., 0] - 2.0 * px[..., 1] + 5.0
    assert np.max(np.abs(full - expected)) < 1e-2
    box = (40, 30, 200, 100)
    part = upsample(coarse, width, height, box)
    assert np.allclose(part, full[30:100, 40:200], atol=1e-3)
    # One value per 3 x 3 block of the box, at its centre: the full upsampling's there.
    sparse = upsample(coarse, width, height, (40, 30, 199, 99), stride=3)
    assert sparse.shape == (23, 53)
    assert np.allclose(sparse, full[31:99:3, 41:199:3], atol=1e-3)
    # ... and per 2 x 2 block, at the centre between four pixels: their mean, for an affine function.
    blocks = upsample(coarse, width, height, (40, 30, 200, 100), stride=2)
    mean = full[30:100, 40:200].reshape(35, 2, 80, 2).mean(axis=(1, 3))
    assert np.allclose(blocks, mean, atol=1e-2)
    with pytest.raises(ValueError, match="strides of 3"):
        upsample(coarse, width, height, box, stride=3)


def test_cell_boxes_and_mixed_cells() -> None:
    width, height = 161, 81
    grid = grid_points(width, height, 16)  # 11 x 6 points, 16 px apart
    marked = np.zeros(grid.shape[:2], bool)
    assert cell_box(marked, width, height) is None
    marked[2, 3] = True
    x0, y0, x1, y1 = cell_box(marked, width, height)  # type: ignore[misc]
    assert x0 <= 48 - 16 and x1 >= 48 + 16 and y0 <= 32 - 16 and y1 >= 32 + 16
    lens = np.zeros(grid.shape[:2], np.int8)
    lens[:, 6:] = 1
    cells = mixed_cells(lens)
    assert cells.shape == (5, 10) and cells[:, 5].all() and cells.sum() == 5
    pixels = cell_pixels(cells, width, height)
    assert pixels[:, 0].min() >= 80 and pixels[:, 0].max() < 97
    assert len(pixels) == 16 * height or len(pixels) == 17 * height
