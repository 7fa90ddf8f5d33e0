"""Freed frame buffers go back to the operating system: a burst of frame-sized buffers made and freed on
a thread of its own (as Zenoh's receive threads do after an outage) leaves its arena resident until
:class:`MemoryReturner` gives the free pages back. The burst runs in a fresh interpreter, whose allocator
has not been shaped by the tests before it."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from teleview.common.memory import MemoryReturner

BURST = textwrap.dedent(
    """
    import json, sys, threading
    from pathlib import Path
    import numpy as np
    from teleview.common.memory import MemoryReturner

    def rss_mb():
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024

    def burst(kept):
        # Frames arriving faster than they are used: 40 JPEG-sized payloads alive at once, then freed;
        # a small object kept from each stops the arena's top from shrinking on its own.
        frames = []
        for i in range(40):
            frames.append(np.full(600_000, i % 251, np.uint8))
            kept.append(np.zeros(64, np.uint8))
        frames.clear()

    np.full(4_000_000, 1, np.uint8)  # one frame-sized buffer freed raises glibc's mmap threshold
    kept = []
    before = rss_mb()
    thread = threading.Thread(target=burst, args=(kept,))
    thread.start()
    thread.join()
    held = rss_mb() - before
    released = MemoryReturner().release() if sys.argv[1] == "release" else False
    print(json.dumps({"held": held, "after": rss_mb() - before, "released": released}))
    """
)


def run_burst(action: str) -> dict[str, float]:
    done = subprocess.run(
        [sys.executable, "-c", BURST, action], capture_output=True, text=True, timeout=60, check=True
    )
    return dict(json.loads(done.stdout))


pytestmark = pytest.mark.skipif(not MemoryReturner().available, reason="no glibc malloc_trim here")


def test_a_burst_freed_on_another_thread_is_given_back() -> None:
    kept = run_burst("keep")
    assert kept["held"] > 10, f"the burst left only {kept['held']:.1f} MB resident: nothing to give back"
    assert kept["after"] > 10, "the allocator gave the burst back by itself: this test shows nothing"
    given = run_burst("release")
    assert given["released"]
    assert given["after"] < given["held"] / 3, f"{given['held']:.1f} MB held, {given['after']:.1f} MB after"
