"""The display loop's pace: the display rate, slowed down when composing costs more than its share.

A display loop that wants more CPU than the machine has to give starves everything behind it (the
decoders, whose frames it needs; the onboard cameras when they share the machine). The pacer measures
what each composite takes in wall time — which grows when the CPU is contended, not only when composing
is slow — and keeps the loop busy for at most ``share`` of the time: ``interval = max(period, cost /
share)``. When the machine frees up, the cost falls and the rate climbs back to the display rate.

The render thread itself seldom waits for the CPU (it is one thread at normal priority); the others do.
So the share also shrinks with the machine's CPU pressure (Linux PSI, ``/proc/pressure/cpu``: the part of
the time some runnable thread was waiting for a core): from ``share`` at 20 % pressure to 40 % of it at
60 % and more. Where PSI is not available the share stays as set.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

#: The part of the wall time the display loop may spend composing; the rest is left to decoding & co.
RENDER_SHARE = 0.5
#: Weight of the newest composite's cost in the running estimate.
COST_ALPHA = 0.2
PSI_CPU = Path("/proc/pressure/cpu")
#: CPU pressure below which the share is kept, above which it is at its least.
PRESSURE_LOW, PRESSURE_HIGH = 0.2, 0.6
LEAST_SHARE_FACTOR = 0.4
PRESSURE_WINDOW_S = 1.0


class CpuPressure:
    """The part of the last second in which some thread of this machine waited for a CPU (0..1)."""

    def __init__(self, path: Path = PSI_CPU, *, window_s: float = PRESSURE_WINDOW_S) -> None:
        self.path = path
        self.window_s = window_s
        self._last: tuple[float, int] | None = None  # (monotonic s, stalled µs)
        self.value = 0.0
        self.available = self._read() is not None

    def _read(self) -> int | None:
        try:
            line = self.path.read_text().splitlines()[0]  # "some avg10=.. avg60=.. avg300=.. total=µs"
            return int(line.rsplit("total=", 1)[1])
        except (OSError, IndexError, ValueError):
            return None

    def update(self, now_s: float | None = None) -> float:
        """The pressure, read again once a window has passed since the last reading."""
        now = time.monotonic() if now_s is None else now_s
        if not self.available or (self._last is not None and now - self._last[0] < self.window_s):
            return self.value
        total = self._read()
        if total is None:
            return self.value
        if self._last is not None:
            self.value = min(1.0, max(0.0, (total - self._last[1]) / 1e6 / (now - self._last[0])))
        self._last = (now, total)
        return self.value


def share_factor(pressure: float) -> float:
    """1 up to ``PRESSURE_LOW``, falling linearly to ``LEAST_SHARE_FACTOR`` at ``PRESSURE_HIGH``."""
    if pressure <= PRESSURE_LOW:
        return 1.0
    x = min(1.0, (pressure - PRESSURE_LOW) / (PRESSURE_HIGH - PRESSURE_LOW))
    return 1.0 - x * (1.0 - LEAST_SHARE_FACTOR)


class RenderPacer:
    """When the next composite may start, from the display rate and what composites cost. Thread-safe."""

    def __init__(
        self,
        rate_hz: float,
        *,
        share: float = RENDER_SHARE,
        alpha: float = COST_ALPHA,
        pressure: CpuPressure | None = None,
    ) -> None:
        if not 1 <= rate_hz <= 240:
            raise ValueError(f"display rate must be within 1..240 Hz, got {rate_hz}")
        if not 0 < share <= 1:
            raise ValueError(f"render share must be within (0, 1], got {share}")
        self.period_ns = int(1e9 / rate_hz)
        self.share = share
        self.alpha = alpha
        self.pressure = pressure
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

    def update_pressure(self, now_s: float | None = None) -> None:
        """Read the machine's CPU pressure again if a window has passed (the display loop calls it)."""
        if self.pressure is not None:
            self.pressure.update(now_s)

    @property
    def effective_share(self) -> float:
        """``share``, less while the machine's CPU is under pressure."""
        return self.share * (1.0 if self.pressure is None else share_factor(self.pressure.value))

    @property
    def interval_ns(self) -> int:
        """The time from one composite's start to the next's."""
        with self._lock:
            cost = self._cost_ns or 0.0
        return max(self.period_ns, int(cost / self.effective_share))

    @property
    def rate_hz(self) -> float:
        return 1e9 / self.interval_ns


#: How far from its tick a composite may move to start just after an attitude sample arrives.
SYNC_WINDOW_NS = 5_000_000


class DisplayClock:
    """When the display loop's next composite starts: on a clock of the pacer's interval, each composite
    moved to the first attitude sample that arrives within ``window`` of its tick (or at once on a command).

    The attitude comes at its own rate (100 Hz from the simulated gimbal, 50-200 Hz from real ones), the
    display at another; on the clock alone a composite starts on average half an attitude period after
    the sample it shows arrived. Started as a sample arrives, it shows that sample at once (at a tick,
    the loop waits for the next sample only if the samples' spacing says it is due within the window);
    the ticks keep the mean rate, and no two composites start closer than the interval less twice the
    window (a third of it at least); a command starts one at once, but not sooner than 3/4 of the
    interval after the last. With ``sync`` off, the composites start on the ticks and nothing else.
    """

    def __init__(self, *, sync: bool = True, window_ns: int = SYNC_WINDOW_NS, start_ns: int = 0) -> None:
        if window_ns < 0:
            raise ValueError(f"sync window must be >= 0 ns, got {window_ns}")
        self.sync = sync
        self.window_ns = window_ns
        self.next_ns = start_ns
        self.last_ns = start_ns
        self._seen_ns = 0
        self._period_ns: float | None = None

    def wait_ns(self, now_ns: int, interval_ns: int, *, attitude_ns: int, command: bool) -> int:
        """0 if a composite should start now; else how long to wait at most (a new attitude sample or a
        command may come sooner: ask again then). ``attitude_ns`` is the newest sample's arrival
        (monotonic), ``command`` whether a command came since the last composite."""
        if not self.sync:
            return max(0, self.next_ns - now_ns)
        self._observe(attitude_ns)
        window = min(self.window_ns, interval_ns // 3)
        opens, closes = self.next_ns - window, self.next_ns + window
        if now_ns >= closes:
            return 0  # no sample came near the tick
        if now_ns >= opens and attitude_ns >= opens:
            return 0  # a sample just came: show it at once
        if now_ns >= self.next_ns and not self._expected_by(attitude_ns, closes):
            return 0  # none is due before the window closes: on the tick
        earliest = self.last_ns + interval_ns * 3 // 4
        if command and now_ns >= earliest:
            return 0
        wake = self.next_ns if now_ns < self.next_ns else closes  # or sooner: a sample or a command
        if command:
            wake = min(wake, earliest)
        return max(0, wake - now_ns)

    def _observe(self, attitude_ns: int) -> None:
        """Track the samples' mean spacing from their arrivals."""
        if attitude_ns == self._seen_ns:
            return
        if self._seen_ns:
            gap = attitude_ns - self._seen_ns
            self._period_ns = gap if self._period_ns is None else 0.8 * self._period_ns + 0.2 * gap
        self._seen_ns = attitude_ns

    def _expected_by(self, attitude_ns: int, deadline_ns: int) -> bool:
        return self._period_ns is not None and attitude_ns + self._period_ns <= deadline_ns

    def started(self, now_ns: int, interval_ns: int) -> None:
        """A composite started at ``now_ns``: the next tick is one interval on, or now if that has passed
        too (a loop that fell behind makes one composite at once, not a burst to catch up)."""
        self.last_ns = now_ns
        self.next_ns = max(self.next_ns + interval_ns, now_ns)
