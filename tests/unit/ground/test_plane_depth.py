"""The plane's distance measured by the PTZ's own motion (:mod:`teleview.ground.plane_depth`)."""

from __future__ import annotations

import numpy as np
import pytest

from teleview.common.geometry import optical_rotation, quat_from_euler
from teleview.common.rig import RigConfig
from teleview.ground.compositor import Motion
from teleview.ground.plane_depth import AGREE, SweepPicture, refine_motion, sweep_plane
from teleview.ground.predict import InspectionPlane
from teleview.sim.render import render_ptz
from teleview.sim.world import default_world

SIZE = (960, 540)
Pictures = tuple[SweepPicture, SweepPicture, SweepPicture, SweepPicture]


@pytest.fixture(scope="module")
def pictures() -> tuple[SweepPicture, SweepPicture, SweepPicture, SweepPicture]:
    """Two pictures 0.5 m apart across a plane 6 m ahead, pitched 10° down; one from the same place as
    the second; one 0.3 m nearer the plane."""
    rig = RigConfig()
    model = rig.ptz.model()
    world = default_world(plane_distance_m=6.0)
    q = quat_from_euler(0.0, np.radians(10.0), 0.0)
    k = model.intrinsics(5.0, SIZE)

    def at(centre: tuple[float, float, float]) -> SweepPicture:
        c = np.asarray(centre, np.float64)
        return SweepPicture(render_ptz(world, model, q, 5.0, size=SIZE, centre=c), k, optical_rotation(q), c)

    return at((0.0, -1.0, 0.0)), at((0.0, -0.5, 0.0)), at((0.0, -0.5, 0.0)), at((0.3, -0.5, 0.0))


@pytest.mark.parametrize("prior_m", [4.5, 5.4, 6.0, 6.6, 7.8])
def test_the_sweep_finds_the_plane_from_a_prior_off_by_up_to_a_quarter(
    pictures: Pictures, prior_m: float
) -> None:
    older, newer, _, _ = pictures
    fit = sweep_plane(older, newer, InspectionPlane(distance_m=prior_m))
    assert fit is not None
    assert fit.distance_m == pytest.approx(6.0, rel=0.005)
    assert fit.score > 0.95 and fit.parallax_px > 10


def test_no_motion_no_depth(pictures: Pictures) -> None:
    _, newer, same, _ = pictures
    assert sweep_plane(same, newer, InspectionPlane(distance_m=6.0)) is None
    with pytest.raises(ValueError, match="finite distance"):
        sweep_plane(same, newer, InspectionPlane())


def test_a_lying_reading_is_corrected_and_a_true_one_kept(
    pictures: Pictures,
) -> None:
    """The motion's plane is from the centre at display (the origin here): the newer picture 0.3 m
    nearer the plane than that, and 0.5 m to the west."""
    older, _, _, nearer = pictures
    lying = Motion((0.3, -0.5, 0.0), plane=InspectionPlane(distance_m=6.6))
    refined, fit = refine_motion(lying, [older], nearer)
    assert fit is not None and refined.plane is not None
    assert fit.distance_m == pytest.approx(5.7, rel=0.005)  # from the newer picture's centre
    assert refined.plane.distance_m == pytest.approx(6.0, rel=0.005)
    near = Motion((0.3, -0.5, 0.0), plane=InspectionPlane(distance_m=6.0 * (1 + AGREE / 2)))
    kept, _ = refine_motion(near, [older], nearer)
    assert kept is near
