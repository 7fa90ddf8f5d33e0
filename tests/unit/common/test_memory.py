"""Freed frame buffers go back to the operating system: a burst of frame-sized buffers made and freed on
a thread of its own (as Zenoh's receive threads do after an outage) leaves its arena resident until
:class:`MemoryReturner` gives the free pages back."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from teleview.common.memory import MemoryReturner


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def burst(kept: list[np.ndarray]) -> None:
    """Frames arriving faster than they are used: 40 JPEG-sized payloads alive at once, then freed; a
    small object kept from each keeps the arena's top from shrinking on its own."""
    frames = []
    for i in range(40):
        frames.append(np.full(600_000, i % 251, np.uint8))  # touched: resident
        kept.append(np.zeros(64, np.uint8))
    frames.clear()


pytestmark = pytest.mark.skipif(not MemoryReturner().available, reason="no glibc malloc_trim here")


def test_a_burst_freed_on_another_thread_is_given_back() -> None:
    # A frame-sized buffer freed once raises glibc's mmap threshold: later ones come from the arenas.
    np.full(4_000_000, 1, np.uint8)  # made and freed at once
    kept: list[np.ndarray] = []
    thread = threading.Thread(target=burst, args=(kept,))
    before = rss_mb()
    thread.start()
    thread.join()
    held = rss_mb() - before
    returner = MemoryReturner()
    assert returner.release()
    after = rss_mb() - before
    assert held > 10, f"the burst left only {held:.1f} MB resident: nothing to give back in this test"
    assert after < held / 3, f"{held:.1f} MB held after the burst, {after:.1f} MB after giving it back"


def test_tick_gives_back_at_most_once_a_period() -> None:
    returner = MemoryReturner(period_s=1.0)
    t0 = time.monotonic()  # just after the returner started its clock
    assert not returner.tick(t0 + 0.5)
    assert returner.tick(t0 + 1.0)
    assert not returner.tick(t0 + 1.5)
    assert returner.tick(t0 + 2.1)
    assert returner.calls == 2
