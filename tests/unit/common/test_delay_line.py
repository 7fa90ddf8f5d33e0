"""The delay line every simulated dead time uses: in order, never early, bounded, on a thread of its own."""

from __future__ import annotations

import threading
import time

import pytest

from teleview.common.delay_line import DelayLine


def test_the_delay_line_emits_in_order_no_earlier_than_due() -> None:
    out: list[tuple[int, int]] = []
    done = threading.Event()

    def emit(item: int) -> None:
        out.append((item, time.time_ns()))
        if len(out) == 3:
            done.set()

    line: DelayLine[int] = DelayLine(0.2, emit)
    try:
        now = time.time_ns()
        stamps = [now, now + 10_000_000, now + 20_000_000]
        for i, stamp in enumerate(stamps):
            line.put(i, stamp)
        assert done.wait(3.0)
        assert [i for i, _ in out] == [0, 1, 2]
        assert all(at >= stamp + 200_000_000 for (_, at), stamp in zip(out, stamps, strict=True))
        assert out[-1][1] - stamps[-1] < 1_000_000_000  # and not much later
    finally:
        line.close()
    with pytest.raises(ValueError, match="cannot be negative"):
        DelayLine(-1.0, emit)


def test_a_bounded_line_drops_the_oldest_and_says_so() -> None:
    out: list[int] = []
    dropped: list[int] = []
    started = threading.Event()
    done = threading.Event()

    def emit(item: int) -> None:
        out.append(item)
        if item == 9:
            done.set()

    line: DelayLine[int] = DelayLine(0.3, emit, limit=3, on_drop=dropped.append, on_start=started.set)
    try:
        assert started.wait(2.0)  # the hook ran on the line's own thread before anything came out
        now = time.time_ns()
        for i in range(10):
            line.put(i, now)
        assert done.wait(3.0)
    finally:
        line.close()
    assert out == [7, 8, 9] and dropped == list(range(7)) and line.dropped == 7
    with pytest.raises(ValueError, match="at least one item"):
        DelayLine(0.1, emit, limit=0)
