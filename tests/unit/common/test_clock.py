from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from teleview.common.clock import ClockOffsetEstimator, RemoteClock, answer_clock_query
from teleview.common.session import open_session
from teleview.harness.processes import LOOPBACK, free_port


def exchange(
    rng: np.random.Generator, offset_ns: int, now_ns: int, base_ns: float, jitter_ns: float
) -> tuple[int, ...]:
    """One request/reply with a fixed path delay plus independent, identically distributed jitter each way."""
    up = base_ns + rng.exponential(jitter_ns)
    down = base_ns + rng.exponential(jitter_ns)
    t0 = now_ns
    t1 = round(t0 + up + offset_ns)
    t2 = t1 + 20_000
    t3 = round(t2 - offset_ns + down)
    return t0, t1, t2, t3


@pytest.mark.parametrize("offset_ns", [123_456_789, -2_000_000_000, 0])
def test_converges_within_a_millisecond_under_symmetric_jitter(offset_ns: int) -> None:
    rng = np.random.default_rng(abs(offset_ns) % 97)
    est = ClockOffsetEstimator()
    now = 10**18
    errors = []
    for i in range(300):  # 10 Hz for 30 s
        assert est.add(*exchange(rng, offset_ns, now + i * 100_000_000, base_ns=5e6, jitter_ns=5e6))
        errors.append(abs(est.offset_ns - offset_ns))  # type: ignore[operator]
    assert max(errors[50:]) < 1e6, f"offset error {max(errors[50:]) / 1e6:.2f} ms after 5 s"
    assert est.rtt_ns is not None and est.rtt_ns >= 10e6  # never below the true path delay
    assert est.to_local(5_000_000_000 + offset_ns) == pytest.approx(5_000_000_000, abs=1e6)


def test_window_forgets_and_inconsistent_exchanges_are_refused() -> None:
    est = ClockOffsetEstimator(window=4, best=2)
    assert est.offset_ns is None and est.to_local(42) == 42
    assert not est.add(100, 50, 40, 200)  # server replied before it received
    assert not est.add(100, 150, 160, 90)  # client received before it sent
    assert est.rejected == 2
    for i in range(10):
        est.add(i * 1000, i * 1000 + 500, i * 1000 + 500, i * 1000 + 1000)
    assert len(est) == 4
    with pytest.raises(ValueError, match="window"):
        ClockOffsetEstimator(window=0)
    with pytest.raises(ValueError, match="best"):
        ClockOffsetEstimator(window=4, best=5)


def test_one_quick_exchange_outweighs_slow_ones_and_the_error_bound_says_so() -> None:
    # A busy first second: seven exchanges with 80 ms round trips, all of it on the way back; one quick one.
    est = ClockOffsetEstimator()
    for i in range(7):
        t0 = i * 10**9
        est.add(t0, t0 + 500_000, t0 + 500_000, t0 + 80_000_000)
    assert est.offset_ns == pytest.approx(-39_500_000)
    assert est.error_ns == 40_000_000
    t0 = 8 * 10**9
    est.add(t0, t0 + 500_000, t0 + 500_000, t0 + 1_000_000)  # the true offset is 0
    assert est.offset_ns == 0.0
    assert est.error_ns == 500_000
    assert est.rtt_ns == 1_000_000


def test_a_remote_clock_feeds_the_estimator_its_caller_maps_times_with() -> None:
    """The ground's ingest maps capture times with its own estimator and hands it to the clock loop; an
    exchange over a real session must land in that one (an empty estimator is falsy, so ``estimator or
    ClockOffsetEstimator()`` once replaced it with a new one and the ground never had an offset)."""
    port = free_port()
    server = open_session(listen=[f"tcp/{LOOPBACK}:{port}"])
    client = open_session(connect=[f"tcp/{LOOPBACK}:{port}"])
    rejected: Counter[str] = Counter()
    try:
        queryable = server.declare_queryable(
            "teleview/uav1/clock", lambda q: answer_clock_query(q, rejected, boot_id="boot-7")
        )
        mine = ClockOffsetEstimator()
        clock = RemoteClock("teleview/uav1/clock", mine)
        assert clock.estimator is mine
        assert clock.reach(client, 10.0)  # the first query may go out before the two sessions have met
        assert len(mine) >= 1 and mine.offset_ns is not None, "no exchange reached the caller's estimator"
        assert clock.boot_id == "boot-7" and not rejected
        queryable.undeclare()
    finally:
        client.close()
        server.close()
