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
        self._arrivals: deque[tuple[int, int, int, int]] = deque()  # (arrival ns, age ns, bytes, lost before)
        self._last_seq: int | None = None
        self._lock = threading.Lock()

    def add(self, arrival_ns: int, capture_ns: int, nbytes: int, seq: int | None = None) -> None:
        """One arrival; ``seq`` (frames) lets gaps count as frames lost on the way."""
        with self._lock:
            lost = 0
            if seq is not None:
                if self._last_seq is not None and 0 < seq - self._last_seq < 1000:
                    lost = seq - self._last_seq - 1
                self._last_seq = seq  # a restarted sender starts again from 1
            self._arrivals.append((arrival_ns, arrival_ns - capture_ns, nbytes, lost))
            while self._arrivals and self._arrivals[0][0] < arrival_ns - MIN_WINDOW_NS:
                self._arrivals.popleft()

    def age_p95_ms(self, now_ns: int, window_ns: int = MIN_WINDOW_NS) -> float | None:
        """The p95 age on arrival over a longer window (at most the half minute kept)."""
        with self._lock:
            ages = [a[1] for a in self._arrivals if a[0] >= now_ns - window_ns]
        return None if not ages else round(float(np.percentile(np.array(ages, np.float64), 95)) / 1e6, 2)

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
            lost=sum(a[3] for a in recent),
        )
