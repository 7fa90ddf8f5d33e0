"""Where a frame's age goes on its way from the camera to a published composite (``messages.STAGES``).

Each decoded frame keeps the times it passed each stage (ground clock); a composite turns them into stage
durations for its header, and :class:`StageStats` keeps the recent ones for the health report.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from teleview.common.messages import STAGES


@dataclass(frozen=True)
class FrameTimes:
    """When one frame was captured, published onboard, arrived, taken by the decoder and decoded (ns)."""

    capture_ns: int
    publish_ns: int
    arrival_ns: int
    taken_ns: int
    decoded_ns: int

    def stages_ms(self, display_ns: int, published_ns: int) -> dict[str, float]:
        """The stage durations of a composite started at ``display_ns`` and published at ``published_ns``."""
        marks = [
            self.capture_ns,
            self.publish_ns,
            self.arrival_ns,
            self.taken_ns,
            self.decoded_ns,
            display_ns,
            published_ns,
        ]
        return {name: round((b - a) / 1e6, 2) for name, (a, b) in zip(STAGES, pairwise(marks), strict=True)}


class StageStats:
    """The stage durations of the last ``keep`` composites per stream, summarised as p50/p95. Thread-safe."""

    def __init__(self, keep: int = 240) -> None:
        self._keep = keep
        self._items: dict[str, deque[dict[str, float]]] = {}
        self._lock = threading.Lock()

    def add(self, stream: str, stages: dict[str, float]) -> None:
        with self._lock:
            self._items.setdefault(stream, deque(maxlen=self._keep)).append(stages)

    def summary(self) -> dict[str, dict[str, float]]:
        """``{stream: {"<stage>_p50_ms": .., "<stage>_p95_ms": .., "total_p50_ms": ..}}``."""
        with self._lock:
            items = {k: list(v) for k, v in self._items.items() if v}
        out: dict[str, dict[str, float]] = {}
        for stream, rows in items.items():
            figures: dict[str, float] = {}
            for name in (*STAGES, "total"):
                values = np.array(
                    [sum(r.values()) if name == "total" else r.get(name, 0.0) for r in rows], np.float64
                )
                figures[f"{name}_p50_ms"] = round(float(np.percentile(values, 50)), 2)
                figures[f"{name}_p95_ms"] = round(float(np.percentile(values, 95)), 2)
            out[stream] = figures
        return out


class StageCpu:
    """CPU time spent in each stage of the service (the calling thread's CPU clock), summed. Thread-safe.

    OpenCV's own worker threads are not any stage's: a process's CPU beyond the stages' sum is theirs,
    Zenoh's and the interpreter's."""

    def __init__(self) -> None:
        self._ns: dict[str, int] = {}
        self._lock = threading.Lock()

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.thread_time_ns()
        try:
            yield
        finally:
            spent = time.thread_time_ns() - start
            with self._lock:
                self._ns[name] = self._ns.get(name, 0) + spent

    def totals_ns(self) -> dict[str, int]:
        with self._lock:
            return dict(self._ns)
