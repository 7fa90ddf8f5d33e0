"""The plane measured live from the PTZ's motion (:class:`teleview.ground.plane_tracker.PlaneTracker`):
the pictures the display shows, the IMU's noisy attitudes and the autopilot's positions, as the ground
has them."""

from __future__ import annotations

import numpy as np
import pytest

from teleview.common.geometry import quat_from_euler
from teleview.common.rig import RigConfig
from teleview.ground.compositor import Frame, Motion
from teleview.ground.history import NS, AttitudeHistory
from teleview.ground.plane_tracker import PlaneTracker
from teleview.ground.positions import PositionHistory
from teleview.ground.predict import InspectionPlane
from teleview.sim.gimbal_dynamics import GimbalDynamicsConfig, GimbalState, measure
from teleview.sim.render import render_ptz_fast
from teleview.sim.world import default_world

PLANE_M = 6.0
SPEED = 0.5  # m/s east, past the plane north of it


@pytest.fixture(scope="module")
def tracked() -> tuple[PlaneTracker, int]:
    """1.6 s of drift: attitudes at 200 Hz (0.02° noise), positions at 50 Hz, a picture every 0.1 s; the
    prior plane 10 % too far (a rangefinder that lies)."""
    rig = RigConfig()
    model = rig.ptz.model()
    world = default_world(plane_distance_m=PLANE_M)
    q = quat_from_euler(0.0, np.radians(10.0), 0.0)
    rng = np.random.default_rng(5)
    history, positions = AttitudeHistory(), PositionHistory()
    end = 2 * NS
    for i in range(401):
        t = i * NS // 200
        q_meas, rate = measure(
            GimbalState(0.0, 10.0, q, np.zeros(3)), rng, GimbalDynamicsConfig().imu_noise_deg
        )
        history.add(t, q_meas, rate)
        if i % 4 == 0:
            positions.add(t, (0.0, SPEED * t / NS, 0.0), (0.0, SPEED, 0.0), now_ns=end)
    tracker = PlaneTracker(model, history, positions, InspectionPlane(distance_m=PLANE_M * 1.1))
    for i in range(17):
        t = (4 + i) * NS // 10  # 0.4 .. 2.0 s
        centre = np.array([0.0, SPEED * t / NS, 0.0])
        image = render_ptz_fast(world, model, q, 5.0, size=(960, 540), centre=centre)
        tracker.offer(Frame(image, t, 5.0))
    return tracker, end


def test_the_plane_is_measured_where_it_is(tracked: tuple[PlaneTracker, int]) -> None:
    tracker, end = tracked
    measured = tracker.measure(end)
    assert measured is not None and tracker.fits == 1
    print(
        f"plane measured at {measured.offset_m:.3f} m (truly {PLANE_M} m; the prior said {PLANE_M * 1.1:.1f})"
    )
    assert measured.offset_m == pytest.approx(PLANE_M, rel=0.015)


def test_a_wrong_prior_is_corrected_and_a_right_one_kept(tracked: tuple[PlaneTracker, int]) -> None:
    tracker, end = tracked
    tracker.measure(end)
    lying = Motion((0.0, -0.5, 0.0), plane=InspectionPlane(distance_m=PLANE_M * 1.1))
    corrected, why = tracker.apply(lying, end, "rangefinder")
    assert corrected is not None and corrected.plane is not None
    assert corrected.plane.distance_m == pytest.approx(PLANE_M, rel=0.015)
    assert why == "rangefinder, corrected by parallax"
    right = Motion((0.0, -0.5, 0.0), plane=InspectionPlane(distance_m=PLANE_M))
    assert tracker.apply(right, end, "rangefinder") == (right, "rangefinder")
    # Stale: a measurement more than FRESH_S old is not used.
    assert tracker.apply(lying, end + 5 * NS, "rangefinder") == (lying, "rangefinder")
    assert tracker.apply(None, end, "no pose") == (None, "no pose")


def test_nothing_is_measured_without_motion() -> None:
    rig = RigConfig()
    history, positions = AttitudeHistory(), PositionHistory()
    for i in range(201):
        history.add(i * NS // 100, quat_from_euler(0.0, 0.0, 0.0))
        positions.add(i * NS // 100, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), now_ns=2 * NS)
    tracker = PlaneTracker(rig.ptz.model(), history, positions, InspectionPlane(distance_m=PLANE_M))
    image = render_ptz_fast(
        default_world(plane_distance_m=PLANE_M),
        rig.ptz.model(),
        quat_from_euler(0, 0, 0),
        5.0,
        size=(480, 270),
    )
    for i in range(11):
        tracker.offer(Frame(image, i * NS // 5, 5.0))
    assert tracker.measure(2 * NS) is None and tracker.sweeps == 1  # no parallax to measure by
