"""The vehicle's position history: interpolation, bounded extrapolation, refusals, and the motion between a
capture and the display (issue 31)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleview.ground.history import NS, HistoryEmpty
from teleview.ground.positions import BadPose, PositionHistory
from teleview.ground.predict import InspectionPlane

PLANE = InspectionPlane(distance_m=6.0)
NOW = 100 * NS


def drifting(speed: float = 0.5, *, until_ns: int = NOW, hz: float = 50.0) -> PositionHistory:
    """A vehicle drifting east at ``speed`` m/s for the two seconds before ``until_ns``."""
    h = PositionHistory()
    for i in range(int(2 * hz) + 1):
        t = until_ns - round((2.0 - i / hz) * NS)
        h.add(t, (0.0, speed * t / NS, -5.0), (0.0, speed, 0.0), now_ns=until_ns)
    return h


def test_positions_are_interpolated_and_extrapolated_with_the_velocity_up_to_a_bound() -> None:
    h = drifting()
    assert h.at(NOW - NS // 2)[1] == pytest.approx(0.5 * (NOW / NS - 0.5), abs=1e-9)
    assert h.at(NOW + NS // 5)[1] == pytest.approx(0.5 * (NOW / NS + 0.2), abs=1e-9)
    # Past max_extrapolation_s (0.5 s) it holds where the bound puts it.
    assert h.at(NOW + 3 * NS)[1] == pytest.approx(0.5 * (NOW / NS + 0.5), abs=1e-9)


def test_noisy_positions_are_smoothed_by_the_fitted_line() -> None:
    rng = np.random.default_rng(3)
    h = PositionHistory()
    errors_raw = []
    for i in range(101):
        t = NOW - round((2.0 - i / 50) * NS)
        noise = rng.normal(0.0, 0.005, 3)
        errors_raw.append(abs(noise[1]))
        h.add(t, np.array([0.0, 0.5 * t / NS, 0.0]) + noise, (0.0, 0.5, 0.0), now_ns=NOW)
    t = NOW - NS
    assert abs(h.at(t)[1] - 0.5 * t / NS) < float(np.mean(errors_raw))


def test_the_motion_is_where_each_camera_captured_from_the_centre_at_display() -> None:
    h = drifting()
    motion, source = h.motion(
        ptz_capture_ns=NOW - NS, omni_capture_ns=NOW - NS // 2, display_ns=NOW, plane=PLANE, now_ns=NOW
    )
    assert motion is not None and source == "config"
    assert motion.ptz_capture == pytest.approx((0.0, -0.5, 0.0), abs=1e-9)
    assert motion.omni_capture == pytest.approx((0.0, -0.25, 0.0), abs=1e-9)
    assert motion.plane == PLANE


def test_the_rangefinder_sets_the_plane_moved_by_the_motion_since_it_read() -> None:
    h = PositionHistory()
    for i in range(101):  # approaching the plane (north) at 1 m/s
        t = NOW - round((2.0 - i / 50) * NS)
        h.add(t, (t / NS, 0.0, 0.0), (1.0, 0.0, 0.0), now_ns=NOW)
    h.add_range(NOW - NS, 7.0, now_ns=NOW)
    motion, source = h.motion(
        ptz_capture_ns=NOW - NS, omni_capture_ns=None, display_ns=NOW, plane=PLANE, now_ns=NOW
    )
    assert source == "rangefinder" and motion is not None and motion.plane is not None
    assert motion.plane.distance_m == pytest.approx(6.0, abs=1e-6)  # 7 m a second ago, 1 m nearer now


@pytest.mark.parametrize(
    ("position", "velocity", "reason"),
    [
        ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), "not_finite"),
        ((0.0, 0.0, 0.0), (0.0, math.inf, 0.0), "not_finite"),
        ((2e4, 0.0, 0.0), (0.0, 0.0, 0.0), "absurd"),
        ((0.0, 0.0, 0.0), (90.0, 0.0, 0.0), "absurd"),
    ],
)
def test_positions_no_vehicle_has_are_refused_and_counted(
    position: tuple[float, float, float], velocity: tuple[float, float, float], reason: str
) -> None:
    h = drifting()
    with pytest.raises(BadPose) as err:
        h.add(NOW + NS // 100, position, velocity, now_ns=NOW + NS // 100)
    assert err.value.reason == reason and h.rejected[reason] == 1
    assert len(h) == 101  # nothing stored


def test_a_jump_future_stamp_and_bad_range_are_refused_and_the_prediction_falls_back() -> None:
    h = drifting()
    t = NOW + NS // 100  # 10 ms after the newest
    with pytest.raises(BadPose, match=r"jumps 1000\.0 m in 10\.0 ms"):
        h.add(t, (1000.0, 0.5 * t / NS, -5.0), (0.0, 0.5, 0.0), now_ns=t)
    motion, why = h.motion(ptz_capture_ns=NOW - NS, omni_capture_ns=None, display_ns=t, plane=PLANE, now_ns=t)
    assert motion is None and why == "refused: jump"
    later = t + 2 * NS  # a second of good samples after the hold: predicted through the plane again
    h2 = drifting(until_ns=later)
    with pytest.raises(BadPose):
        h2.add(later + 10 * NS, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), now_ns=later)
    assert h2.rejected["future"] == 1
    for bad in (0.0, -1.0, math.nan, 1e6):
        with pytest.raises(BadPose):
            h2.add_range(later, bad, now_ns=later)
    assert h2.rejected["bad_range"] == 4
    assert h2.refusing(later) == "bad_range"
    assert h2.refusing(later + 2 * NS) is None


def test_without_positions_the_prediction_is_rotation_only() -> None:
    h = PositionHistory()
    motion, why = h.motion(
        ptz_capture_ns=NOW - NS, omni_capture_ns=None, display_ns=NOW, plane=PLANE, now_ns=NOW
    )
    assert motion is None and why == "no pose"
    with pytest.raises(HistoryEmpty):
        h.at(NOW)
    far = drifting()
    motion, why = far.motion(
        ptz_capture_ns=NOW - 5 * NS, omni_capture_ns=None, display_ns=NOW, plane=PLANE, now_ns=NOW
    )
    assert motion is None and why == "pose history too short"
    motion, why = far.motion(
        ptz_capture_ns=NOW - NS, omni_capture_ns=None, display_ns=NOW, plane=InspectionPlane(), now_ns=NOW
    )
    assert motion is None and why == "no plane"
