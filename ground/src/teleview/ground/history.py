"""Attitude history: time-indexed quaternions, bounded by duration, with slerp and bounded extrapolation.

Times are integer nanoseconds on one clock (the ground's, after offset mapping). Samples may arrive out
of order or twice; bad quaternions are refused and counted by reason, never stored.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from teleview.common.geometry import (
    InvalidQuaternion,
    Quat,
    as_quat,
    euler_from_quat,
    extrapolate,
    quat_from_rotvec,
    quat_multiply,
    rate_between,
    slerp,
)

NS = 1_000_000_000
#: How far ahead of the ground clock a capture stamp may be before it is refused as a bad stamp.
FUTURE_TOLERANCE_NS = 2_000_000_000


#: A measured rate beyond this is no gimbal's (a fast one turns at 10 rad/s), rad/s: refused, since the
#: extrapolation's rotation angle would overflow.
MAX_RATE_RAD_S = 100.0


class HistoryError(LookupError):
    """A time the history cannot answer for."""


class HistoryEmpty(HistoryError):
    """No sample has been stored yet."""


class TimeTooOld(HistoryError):
    """A time before the oldest stored sample (the buffer no longer holds it)."""


@dataclass(frozen=True)
class Commanded:
    """A rate set-point the gimbal turns towards as a first-order lag: when it was heard (this clock), its
    earth-frame rates, the gimbal's time constant, and how long it holds without a newer one (the onboard
    command watchdog stops the gimbal after that)."""

    t_ns: int
    yaw_deg_s: float
    pitch_deg_s: float
    lag_s: float
    hold_ns: int

    def rotation(self, q: Quat, rate: NDArray[np.float64], t_ns: int, end_ns: int) -> NDArray[np.float64]:
        """The rotation vector from attitude ``q`` turning at ``rate`` at ``t_ns`` until ``end_ns``: the
        measured rate until the command was heard, then relaxing from it towards the commanded rate."""
        yaw = euler_from_quat(q)[0]
        target = np.array([0.0, 0.0, math.radians(self.yaw_deg_s)]) + math.radians(
            self.pitch_deg_s
        ) * np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        start = max(t_ns, self.t_ns)
        held, d = (start - t_ns) / NS, (end_ns - start) / NS
        if d <= 0:
            return rate * (end_ns - t_ns) / NS
        settled = self.lag_s * (1.0 - math.exp(-d / self.lag_s)) if self.lag_s > 0 else 0.0
        return np.asarray(rate * held + target * d + (rate - target) * settled)


@dataclass(frozen=True)
class Lookup:
    """An attitude at a requested time, and how far past the newest sample it was extrapolated."""

    q: Quat
    extrapolated_ns: int
    clamped: bool


class AttitudeHistory:
    """Attitude samples of one body over the last ``duration_s`` seconds.

    ``max_extrapolation_s`` bounds how far past the newest sample :meth:`lookup` extrapolates by the
    angular rate; a later time is answered at that bound and flagged ``clamped``.
    """

    def __init__(self, *, duration_s: float = 10.0, max_extrapolation_s: float = 0.25) -> None:
        if not duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        if not max_extrapolation_s >= 0:
            raise ValueError(f"max_extrapolation_s must be >= 0, got {max_extrapolation_s}")
        self.duration_ns = int(duration_s * NS)
        self.max_extrapolation_ns = int(max_extrapolation_s * NS)
        self._t: list[int] = []
        self._q: list[Quat] = []
        self._rate: list[NDArray[np.float64] | None] = []
        self.rejected: Counter[str] = Counter()
        self._commanded: Commanded | None = None
        self._lock = threading.RLock()  # samples arrive on one thread, lookups come from another

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest_ns(self) -> int:
        if not self._t:
            raise HistoryEmpty("attitude history is empty")
        return self._t[-1]

    @property
    def oldest_ns(self) -> int:
        if not self._t:
            raise HistoryEmpty("attitude history is empty")
        return self._t[0]

    def add(self, t_ns: int, q: ArrayLike, rate: ArrayLike | None = None) -> bool:
        """Store a sample; return False (and count why) if it is refused or a duplicate."""
        try:
            unit = as_quat(q)
        except InvalidQuaternion as exc:
            self.rejected[exc.reason] += 1
            return False
        w = None
        if rate is not None:
            w = np.asarray(rate, dtype=np.float64)
            if w.shape != (3,) or not np.all(np.isfinite(w)) or float(np.abs(w).max()) > MAX_RATE_RAD_S:
                self.rejected["bad_rate"] += 1
                return False
        t = int(t_ns)
        with self._lock:
            if self._t and t < self._t[-1] - self.duration_ns:
                self.rejected["too_old"] += 1
                return False
            i = bisect.bisect_left(self._t, t)
            if i < len(self._t) and self._t[i] == t:
                self.rejected["duplicate"] += 1
                return False
            self._t.insert(i, t)
            self._q.insert(i, unit)
            self._rate.insert(i, w)
            self._trim()
            return True

    def _trim(self) -> None:
        cut = bisect.bisect_left(self._t, self._t[-1] - self.duration_ns)
        if cut:
            del self._t[:cut], self._q[:cut], self._rate[:cut]

    def _rate_at_newest(self) -> NDArray[np.float64]:
        stored = self._rate[-1]
        if stored is not None:
            return stored
        if len(self._t) < 2:
            return np.zeros(3)
        dt = (self._t[-1] - self._t[-2]) / NS
        return rate_between(self._q[-2], self._q[-1], dt)

    def command(self, commanded: Commanded | None) -> None:
        """The gimbal's newest rate set-point (None: none, or an angle set-point): extrapolation past the
        newest sample then follows the gimbal's response to it, which the samples do not show yet."""
        with self._lock:
            self._commanded = commanded

    @property
    def commanded(self) -> Commanded | None:
        """The rate set-point the extrapolation follows (None: none)."""
        with self._lock:
            return self._commanded

    def lookup(self, t_ns: int) -> Lookup:
        """Attitude at ``t_ns``: slerp inside the buffer, extrapolation by angular rate past its end (towards
        the commanded rate while a command holds)."""
        with self._lock:
            return self._lookup(int(t_ns))

    def _lookup(self, t_ns: int) -> Lookup:
        if not self._t:
            raise HistoryEmpty("attitude history is empty")
        t = int(t_ns)
        if t < self._t[0]:
            raise TimeTooOld(
                f"time {t} ns is {(self._t[0] - t) / 1e6:.1f} ms before the oldest attitude sample "
                f"(history holds {(self._t[-1] - self._t[0]) / 1e9:.2f} s)"
            )
        if t >= self._t[-1]:
            ahead = t - self._t[-1]
            clamped = ahead > self.max_extrapolation_ns
            ahead = min(ahead, self.max_extrapolation_ns)
            if ahead == 0:
                return Lookup(self._q[-1], 0, clamped)
            c, newest = self._commanded, self._t[-1]
            if c is not None and newest + ahead - c.t_ns < c.hold_ns:
                turn = c.rotation(self._q[-1], self._rate_at_newest(), newest, newest + ahead)
                return Lookup(quat_multiply(quat_from_rotvec(turn), self._q[-1]), ahead, clamped)
            q = extrapolate(self._q[-1], self._rate_at_newest(), ahead / NS)
            return Lookup(q, ahead, clamped)
        i = bisect.bisect_right(self._t, t)
        t0, t1 = self._t[i - 1], self._t[i]
        if t == t0:
            return Lookup(self._q[i - 1], 0, False)
        return Lookup(slerp(self._q[i - 1], self._q[i], (t - t0) / (t1 - t0)), 0, False)

    def smoothed(self, t_ns: int, half_window_ns: int) -> Quat:
        """The mean of the samples within ``half_window_ns`` of ``t_ns`` (an IMU's noise averaged, for a
        time in the past that a window fits round), or :meth:`at` where fewer than three are there."""
        with self._lock:
            lo = bisect.bisect_left(self._t, t_ns - half_window_ns)
            hi = bisect.bisect_right(self._t, t_ns + half_window_ns)
            if hi - lo < 3 or hi == len(self._t):
                return self.at(t_ns)
            ref = self._q[lo]
            total = sum((q if float(np.dot(q, ref)) >= 0 else -q) for q in self._q[lo:hi])
            return as_quat(np.asarray(total) / (hi - lo))

    def at(self, t_ns: int) -> Quat:
        """The attitude quaternion at ``t_ns`` (see :meth:`lookup`)."""
        return self.lookup(t_ns).q
