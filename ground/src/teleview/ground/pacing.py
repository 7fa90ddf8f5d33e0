"""The display loop's pace: the display rate, slowed down when composing costs more than its share.

A display loop that wants more CPU than the machine has to give starves everything behind it (the
decoders, whose frames it needs; the onboard cameras when they share the machine). The pacer measures
what each composite takes in wall time — which grows when the CPU is contended, not only when composing
is slow — and keeps the loop busy for at most ``share`` of the time: ``interval = max(period, cost /
share)``. When the machine frees up, the cost falls and the rate climbs back to the display rate.
"""

from __future__ import annotations

import threading

#: The part of the wall time the display loop may spend composing; the rest is left to decoding & co.
RENDER_SHARE = 0.5
#: Weight of the newest composite's cost in the running estimate.
COST_ALPHA = 0.2


class RenderPacer:
    """When the next composite may start, from the display rate and what composites cost. Thread-safe."""

    def __init__(self, rate_hz: float, *, share: float = RENDER_SHARE, alpha: float = COST_ALPHA) -> None:
        if not 1 <= rate_hz <= 240:
            raise ValueError(f"display rate must be within 1..240 Hz, got {rate_hz}")
        if not 0 < share <= 1:
            raise ValueError(f"render share must be within (0, 1], got {share}")
        self.period_ns = int(1e9 / rate_hz)
        self.share = share
        self.alpha = alpha
        self._cost_ns: float | None = None
        self._lock = threading.Lock()

    def record(self, cost_ns: int) -> None:
        """One composite took ``cost_ns`` of wall time (compose, encode, publish)."""
        with self._lock:
            c = float(max(0, cost_ns))
            self._cost_ns = c if self._cost_ns is None else (1 - self.alpha) * self._cost_ns + self.alpha * c

    @property
    def cost_ms(self) -> float:
        with self._lock:
            return 0.0 if self._cost_ns is None else self._cost_ns / 1e6

    @property
    def interval_ns(self) -> int:
        """The time from one composite's start to the next's."""
        with self._lock:
            cost = self._cost_ns or 0.0
        return max(self.period_ns, int(cost / self.share))

    @property
    def rate_hz(self) -> float:
        return 1e9 / self.interval_ns
