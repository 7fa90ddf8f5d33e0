"""What the ground tells the onboard service about the video link: per camera, the frames received per
second and their age on arrival, from which the onboard side fits quality, size and rate to the link
(:mod:`teleview.onboard.link_adapt`)."""

from __future__ import annotations

import threading
from collections import deque

import numpy as np

from teleview.common.messages import CameraFeedback

WINDOW_NS = 1_000_000_000  # rates and percentiles over the last second
MIN_WINDOW_NS = 30_000_000_000  # the least age over the last half minute: the link's own latency


class ReceptionStats:
    """Arrivals of one camera's frames. Thread-safe."""

    def __init__(self) -> None:
        self._arrivals: deque[tuple[int, int, int]] = deque()  # (arrival ns, age ns, bytes)
        self._lock = threading.Lock()

    def add(self, arrival_ns: int, capture_ns: int, nbytes: int) -> None:
        with self._lock:
            self._arrivals.append((arrival_ns, arrival_ns - capture_ns, nbytes))
            while self._arrivals and self._arrivals[0][0] < arrival_ns - MIN_WINDOW_NS:
                self._arrivals.popleft()

    def report(self, now_ns: int) -> CameraFeedback | None:
        """The last second's figures; None when nothing arrived in it."""
        with self._lock:
            kept = [a for a in self._arrivals if a[0] >= now_ns - MIN_WINDOW_NS]
        recent = [a for a in kept if a[0] >= now_ns - WINDOW_NS]
        if not recent:
            return None
        ages = np.array([a[1] for a in recent], dtype=np.float64) / 1e6
        return CameraFeedback(
            fps=float(len(recent)) * 1e9 / WINDOW_NS,
            age_p50_ms=round(float(np.percentile(ages, 50)), 2),
            age_p95_ms=round(float(np.percentile(ages, 95)), 2),
            age_min_ms=round(min(a[1] for a in kept) / 1e6, 2),
            bytes_per_s=float(sum(a[2] for a in recent)) * 1e9 / WINDOW_NS,
        )
