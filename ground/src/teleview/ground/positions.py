"""The vehicle's position history and the inspection plane's range: where the cameras were when they
captured, and where they are at display time (issue 31's prediction through translation).

Positions are local NED (the world frame, m) with their velocity, on the ground's clock. Between samples
the position is interpolated; past the newest it is extrapolated with the newest velocity, at most
``max_extrapolation_s``. A sample that cannot be a vehicle's is refused, counted by reason, and makes the
prediction rotation-only until good samples come again: not finite, absurd (farther than
:data:`MAX_DISTANCE_M` from the origin, or faster than :data:`MAX_SPEED_M_S`), a jump (the implied speed
from its neighbour beyond :data:`MAX_SPEED_M_S`), or from the future. Ranges that are not positive and
finite are refused the same way.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from teleview.ground.compositor import Motion
from teleview.ground.history import FUTURE_TOLERANCE_NS, NS, HistoryEmpty, TimeTooOld
from teleview.ground.predict import InspectionPlane

F64 = NDArray[np.float64]

#: A local position farther than this from its origin is no inspection flight's (m).
MAX_DISTANCE_M = 10_000.0
#: No multirotor inspecting a structure moves faster than this (m/s); a larger speed, reported or
#: implied by two positions, is refused.
MAX_SPEED_M_S = 40.0
#: The longest range a rangefinder reports that we take (m).
MAX_RANGE_M = 200.0
#: Refused samples hold the prediction rotation-only for this long (ns) after the last one.
REFUSAL_HOLD_NS = NS


class BadPose(ValueError):
    """A position, velocity or range refused; ``reason`` names why (the counters' key)."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Range:
    """A rangefinder's distance to the inspection plane along its normal, and when it was measured."""

    t_ns: int
    distance_m: float


class PositionHistory:
    """Vehicle positions and velocities over the last ``duration_s`` seconds, and the newest range."""

    def __init__(
        self,
        *,
        duration_s: float = 10.0,
        max_extrapolation_s: float = 0.5,
        range_hold_s: float = 2.0,
        smooth_s: float = 0.1,
    ) -> None:
        if not duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        if not max_extrapolation_s >= 0:
            raise ValueError(f"max_extrapolation_s must be >= 0, got {max_extrapolation_s}")
        self.duration_ns = int(duration_s * NS)
        self.max_extrapolation_ns = int(max_extrapolation_s * NS)
        self.range_hold_ns = int(range_hold_s * NS)
        self.smooth_ns = int(smooth_s * NS)
        self._t: list[int] = []
        self._p: list[F64] = []
        self._v: list[F64] = []
        self._range: Range | None = None
        self.rejected: Counter[str] = Counter()
        #: The newest refusal: its reason and when it came (ground clock, ns).
        self.last_refusal: tuple[str, int] | None = None
        self._lock = threading.RLock()

    def __len__(self) -> int:
        return len(self._t)

    def _refuse(self, reason: str, message: str, now_ns: int) -> BadPose:
        self.refuse(reason, now_ns)
        return BadPose(reason, message)

    def refuse(self, reason: str, now_ns: int) -> None:
        """Count a sample refused before it reached here (one that would not decode): the prediction is
        rotation-only for a while, as after any refusal."""
        with self._lock:
            self.rejected[reason] += 1
            self.last_refusal = (reason, now_ns)

    def add(self, t_ns: int, position: ArrayLike, velocity: ArrayLike, *, now_ns: int) -> None:
        """Store a sample stamped ``t_ns``; raises :class:`BadPose` (counted) if it is refused."""
        p = np.asarray(position, np.float64).reshape(-1)
        v = np.asarray(velocity, np.float64).reshape(-1)
        t = int(t_ns)
        with self._lock:
            if p.shape != (3,) or v.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
                raise self._refuse("not_finite", f"position {p} or velocity {v} is not finite", now_ns)
            if float(np.linalg.norm(p)) > MAX_DISTANCE_M or float(np.linalg.norm(v)) > MAX_SPEED_M_S:
                raise self._refuse(
                    "absurd", f"position {p} m or velocity {v} m/s is beyond any inspection flight", now_ns
                )
            if t > now_ns + FUTURE_TOLERANCE_NS:
                raise self._refuse(
                    "future", f"pose stamped {(t - now_ns) / 1e6:.0f} ms in the future", now_ns
                )
            self._check_jump(t, p, now_ns)
            i = bisect.bisect_left(self._t, t)
            if i < len(self._t) and self._t[i] == t:
                self.rejected["duplicate"] += 1
                return
            if self._t and t < self._t[-1] - self.duration_ns:
                self.rejected["too_old"] += 1
                return
            self._t.insert(i, t)
            self._p.insert(i, p)
            self._v.insert(i, v)
            cut = bisect.bisect_left(self._t, self._t[-1] - self.duration_ns)
            if cut:
                del self._t[:cut], self._p[:cut], self._v[:cut]

    def _check_jump(self, t: int, p: F64, now_ns: int) -> None:
        i = bisect.bisect_left(self._t, t)
        for j in (i - 1, i):
            if 0 <= j < len(self._t) and self._t[j] != t:
                speed = float(np.linalg.norm(p - self._p[j])) / (abs(t - self._t[j]) / NS)
                if speed > MAX_SPEED_M_S:
                    raise self._refuse(
                        "jump",
                        f"position jumps {np.linalg.norm(p - self._p[j]):.1f} m in "
                        f"{abs(t - self._t[j]) / 1e6:.1f} ms ({speed:.0f} m/s)",
                        now_ns,
                    )

    def add_range(self, t_ns: int, distance_m: float, *, now_ns: int) -> None:
        """The rangefinder's distance to the plane at ``t_ns``; raises :class:`BadPose` if refused."""
        with self._lock:
            if not (math.isfinite(distance_m) and 0.0 < distance_m <= MAX_RANGE_M):
                raise self._refuse(
                    "bad_range", f"range {distance_m} m is not in (0, {MAX_RANGE_M:g}]", now_ns
                )
            if t_ns > now_ns + FUTURE_TOLERANCE_NS:
                raise self._refuse(
                    "future", f"range stamped {(t_ns - now_ns) / 1e6:.0f} ms in the future", now_ns
                )
            if self._range is None or t_ns >= self._range.t_ns:
                self._range = Range(int(t_ns), float(distance_m))

    def at(self, t_ns: int) -> F64:
        """The position at ``t_ns``: a straight line fitted to the samples within ``smooth_s`` of it (the
        autopilot's positions are noisy at the millimetre scale that a plane a few metres off shows), or
        past the newest sample, the line's value there moved on by the newest velocity (bounded)."""
        with self._lock:
            if not self._t:
                raise HistoryEmpty("position history is empty")
            t = int(t_ns)
            if t < self._t[0]:
                raise TimeTooOld(f"time {t} ns is {(self._t[0] - t) / 1e6:.1f} ms before the oldest position")
            if t >= self._t[-1]:
                ahead = min(t - self._t[-1], self.max_extrapolation_ns) / NS
                return np.asarray(self._fit(self._t[-1]) + self._v[-1] * ahead)
            return self._fit(t)

    def _fit(self, t: int) -> F64:
        lo = bisect.bisect_left(self._t, t - self.smooth_ns)
        hi = bisect.bisect_right(self._t, t + self.smooth_ns)
        if hi - lo < 3:  # too few to fit: interpolate between the neighbours
            i = min(max(bisect.bisect_right(self._t, t), 1), len(self._t) - 1)
            if i == 0 or len(self._t) == 1:
                return self._p[0].copy()
            t0, t1 = self._t[i - 1], self._t[i]
            f = (t - t0) / (t1 - t0)
            return np.asarray(self._p[i - 1] * (1.0 - f) + self._p[i] * f)
        # Least squares of p = a + b dt, in closed form: the line through the means.
        dt = (np.asarray(self._t[lo:hi], np.float64) - t) / NS
        p = np.stack(self._p[lo:hi])
        dt_mean, p_mean = dt.mean(), p.mean(axis=0)
        d = dt - dt_mean
        slope = (d @ (p - p_mean)) / float(d @ d)
        return np.asarray(p_mean - slope * dt_mean)

    def velocity(self) -> F64:
        """The newest velocity (m/s, NED)."""
        with self._lock:
            if not self._v:
                raise HistoryEmpty("position history is empty")
            return self._v[-1].copy()

    def plane_distance(self, plane: InspectionPlane, display_ns: int) -> float | None:
        """The plane's distance from the centre at ``display_ns``: the newest range (held at most
        ``range_hold_s``) moved by the motion since it was measured; None without a recent range."""
        with self._lock:
            r = self._range
            if r is None or display_ns - r.t_ns > self.range_hold_ns:
                return None
            n = np.asarray(plane.normal, np.float64)
            try:
                moved = float(n @ (self.at(display_ns) - self.at(r.t_ns)))
            except (HistoryEmpty, TimeTooOld):
                moved = 0.0
            return r.distance_m - moved

    def refusing(self, now_ns: int) -> str | None:
        """The reason the prediction is rotation-only now because of a refused sample (None: it is not)."""
        last = self.last_refusal
        if last is None or now_ns - last[1] > REFUSAL_HOLD_NS:
            return None
        return last[0]

    def motion(
        self,
        *,
        ptz_capture_ns: int,
        omni_capture_ns: int | None,
        display_ns: int,
        plane: InspectionPlane,
        now_ns: int,
    ) -> tuple[Motion | None, str]:
        """Where the cameras captured from, relative to the PTZ's centre at ``display_ns``, and the plane
        (the rangefinder's when it reports, else ``plane``); or None and why the prediction is
        rotation-only (no pose yet, a refused sample, a capture older than the history)."""
        refused = self.refusing(now_ns)
        if refused is not None:
            return None, f"refused: {refused}"
        try:
            at_display = self.at(display_ns)
            ptz = np.zeros(3) if ptz_capture_ns == display_ns else self.at(ptz_capture_ns) - at_display
            omni = ptz if omni_capture_ns is None else self.at(omni_capture_ns) - at_display
        except HistoryEmpty:
            return None, "no pose"
        except TimeTooOld:
            return None, "pose history too short"
        ranged = self.plane_distance(plane, display_ns)
        source = "config"
        if ranged is not None and ranged > 0:
            plane = InspectionPlane(normal=plane.normal, distance_m=ranged)
            source = "rangefinder"
        if plane.at_infinity:
            return None, "no plane"
        return Motion(_triple(ptz), _triple(omni), plane), source


def _triple(v: F64) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
