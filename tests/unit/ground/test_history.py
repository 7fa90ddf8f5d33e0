from __future__ import annotations

import math

import numpy as np
import pytest

from teleview.common.geometry import euler_from_quat, extrapolate, quat_from_euler, rotation_angle, slerp
from teleview.ground.history import NS, AttitudeHistory, Commanded, HistoryEmpty, TimeTooOld


def yaw(deg: float) -> np.ndarray:
    return quat_from_euler(math.radians(deg), 0.0, 0.0)


def test_empty_history_says_so() -> None:
    h = AttitudeHistory()
    with pytest.raises(HistoryEmpty):
        h.at(0)
    with pytest.raises(HistoryEmpty):
        _ = h.newest_ns


def test_slerp_inside_and_exact_samples() -> None:
    h = AttitudeHistory()
    h.add(0, yaw(0))
    h.add(NS, yaw(40))
    assert np.allclose(h.at(0), yaw(0))
    assert np.allclose(h.at(NS), yaw(40))
    assert rotation_angle(h.at(NS // 4), yaw(10)) < 1e-9
    assert np.allclose(h.at(NS // 2), slerp(yaw(0), yaw(40), 0.5))


def test_time_before_the_buffer_is_an_explicit_error() -> None:
    h = AttitudeHistory()
    h.add(5 * NS, yaw(0))
    h.add(6 * NS, yaw(1))
    with pytest.raises(TimeTooOld, match=r"1000\.0 ms before the oldest"):
        h.at(4 * NS)


def test_extrapolation_uses_the_reported_rate_and_is_bounded() -> None:
    h = AttitudeHistory(max_extrapolation_s=0.2)
    rate = np.array([0.0, 0.0, math.radians(30)])
    h.add(0, yaw(0), rate)
    h.add(NS, yaw(30), rate)
    ahead = h.lookup(NS + NS // 10)
    assert ahead.extrapolated_ns == NS // 10 and not ahead.clamped
    assert rotation_angle(ahead.q, yaw(33)) < 1e-9
    far = h.lookup(NS + 2 * NS)
    assert far.clamped and far.extrapolated_ns == int(0.2 * NS)
    assert rotation_angle(far.q, yaw(36)) < 1e-9


def test_extrapolation_estimates_the_rate_when_none_is_reported() -> None:
    h = AttitudeHistory()
    h.add(0, yaw(0))
    h.add(NS // 10, yaw(2))  # 20 °/s
    assert rotation_angle(h.at(NS // 10 + NS // 10), yaw(4)) < 1e-9
    single = AttitudeHistory()
    single.add(0, yaw(7))
    assert np.allclose(single.at(NS // 10), yaw(7))  # one sample: no rate known, hold


def test_bounded_by_duration_not_count() -> None:
    h = AttitudeHistory(duration_s=1.0)
    for i in range(1000):  # 10 s at 100 Hz
        assert h.add(i * NS // 100, yaw(i * 0.01))
    assert h.newest_ns - h.oldest_ns <= NS
    assert 99 <= len(h) <= 101
    with pytest.raises(TimeTooOld):
        h.at(5 * NS)
    fast = AttitudeHistory(duration_s=1.0)
    for i in range(5000):  # the same second at 1 kHz holds more samples: the bound is time
        fast.add(i * NS // 1000, yaw(0))
    assert len(fast) > 900


def test_out_of_order_samples_are_placed_in_time_order() -> None:
    h = AttitudeHistory()
    for t, deg in [(0, 0), (3, 30), (1, 10), (2, 20)]:
        assert h.add(t * NS, yaw(deg))
    assert rotation_angle(h.at(NS + NS // 2), yaw(15)) < 1e-9
    assert rotation_angle(h.at(2 * NS + NS // 2), yaw(25)) < 1e-9


def test_duplicates_and_too_old_samples_are_counted() -> None:
    h = AttitudeHistory(duration_s=1.0)
    h.add(10 * NS, yaw(0))
    assert not h.add(10 * NS, yaw(5))
    assert not h.add(8 * NS, yaw(5))
    assert h.rejected == {"duplicate": 1, "too_old": 1}
    assert np.allclose(h.at(10 * NS), yaw(0))


@pytest.mark.parametrize(
    ("q", "reason"),
    [
        ([math.nan, 0, 0, 0], "nan"),
        ([0, 0, 0, 0], "zero"),
        ([0.5, 0, 0, 0], "non_unit"),
        ([1, 0, 0], "shape"),
    ],
)
def test_bad_quaternions_are_refused_with_a_counted_reason(q: list[float], reason: str) -> None:
    h = AttitudeHistory()
    assert not h.add(0, q)
    assert h.rejected[reason] == 1
    assert len(h) == 0


def test_bad_rates_are_refused() -> None:
    h = AttitudeHistory()
    assert not h.add(0, yaw(0), [math.inf, 0, 0])
    # Finite but no gimbal's: extrapolating by it overflowed the rotation angle (found by the fuzz test).
    assert not h.add(1, yaw(0), [0, 0, 1.34e154])
    assert h.rejected["bad_rate"] == 2
    assert h.add(2, yaw(0), [0, 0, 5.0]) and np.all(np.isfinite(h.at(2 + 10**8)))


def test_constructor_checks_its_bounds() -> None:
    with pytest.raises(ValueError, match="duration_s"):
        AttitudeHistory(duration_s=0)
    with pytest.raises(ValueError, match="max_extrapolation_s"):
        AttitudeHistory(max_extrapolation_s=-1)


def test_extrapolation_agrees_with_geometry() -> None:
    h = AttitudeHistory()
    q = quat_from_euler(0.2, 0.1, 0.0)
    rate = np.array([0.1, 0.2, 0.3])
    h.add(0, q, rate)
    assert np.allclose(h.at(NS // 20), extrapolate(q, rate, 0.05))


def test_extrapolation_follows_the_gimbal_towards_a_commanded_rate() -> None:
    """A still gimbal, then a 60°/s yaw command heard at the newest sample: 40 ms later the view has turned
    as a gimbal with a 50 ms lag does (0.75°), where the measured rate alone would not move it at all; a
    command older than its hold no longer counts."""
    h = AttitudeHistory()
    still = quat_from_euler(0.3, 0.1, 0.0)
    for i in range(11):
        h.add(i * NS // 100, still, np.zeros(3))
    newest = NS // 10
    assert rotation_angle(h.at(newest + 40_000_000), still) < 1e-9
    h.command(Commanded(t_ns=newest, yaw_deg_s=60.0, pitch_deg_s=0.0, lag_s=0.05, hold_ns=NS // 2))
    turned = h.at(newest + 40_000_000)
    expected = 60.0 * (0.04 - 0.05 * (1 - math.exp(-0.8)))
    assert math.degrees(rotation_angle(turned, still)) == pytest.approx(expected, rel=1e-6)
    yaw = math.degrees(euler_from_quat(turned)[0] - 0.3)
    assert yaw == pytest.approx(expected, rel=1e-6)  # about the vertical, to the right
    assert rotation_angle(h.at(newest // 2), still) < 1e-9  # the past stays as it was measured
    h.command(Commanded(t_ns=newest - NS, yaw_deg_s=60.0, pitch_deg_s=0.0, lag_s=0.05, hold_ns=NS // 2))
    assert rotation_angle(h.at(newest + 40_000_000), still) < 1e-9
