"""Control of one pose axis through vision dead time: the cascaded modified Smith predictor of seed 001
(Fig. 4.7, after Hongdong et al.) and the feedback P controller it is compared with.

The plant is an integrator seen through the dead time, G = e^(-t_d s)/s (4.8): the arm's TCP under a
velocity command, observed by a camera whose pose estimate is t_d late. Per control period the predictor

- runs its delay-free model of the plant, ŷ0 = G0m u = u/s, on its own set-point output u;
- compares the measurement with that model delayed by the model dead time t_m: ε = y - ŷ0·e^(-t_m s);
  t_m is either fixed, or measured: the age of the measurement being applied (its capture time, so the
  model output compared with it is the one of the moment it shows, however late it came);
- sets u = C1·(C·(r - ŷ0 - ε) - ŷ0) with C = K_c(1 + 1/(T_c s)) (PI, 4.19) and C1 = K_c1 (P, 4.20);
- adds the disturbance path u2 = -C2·ε with C2 = K_c2 (P), and commands v = u + u2.

This realises G_yr = C C1 G0m/(1 + G0m C1 (1 + C))·e^(-t_d s) (4.9) and G_yd (4.10); with the tuning
4.24-4.25 (T_c = λ, K_c = 1, K_c1 = 1/λ) the set-point response is the FOPDT 1/(λs + 1)·e^(-t_d s)
(4.21), and K_c2 = 1/(2 t_d) (4.18) is below the ultimate gain π/(2 t_d) (4.17).

Discrete time: forward Euler at the control period, the same integrator the simulated plant uses.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class SmithGains:
    k_c: float
    t_c: float
    k_c1: float
    k_c2: float


def ultimate_gain(t_d: float) -> float:
    """K_uc2 = π/(2 t_d) (4.17): C2 must stay below it for 1 + C2 G0m e^(-t_d s) to be stable."""
    if t_d <= 0:
        raise ValueError(f"dead time must be positive, got {t_d}")
    return math.pi / (2 * t_d)


def optimal_k_c2(t_d: float) -> float:
    """K_c2 = 1/(2 t_d) (4.18), the phase margin of 61.3° that Matausek and Micic give."""
    if t_d <= 0:
        raise ValueError(f"dead time must be positive, got {t_d}")
    return 1.0 / (2 * t_d)


def tune(lam: float, t_d: float, *, t_c: float | None = None, k_c2: float | None = None) -> SmithGains:
    """Gains for a set-point response 1/(λs + 1)·e^(-t_d s): K_c = T_c/λ (4.22), K_c1 = 1/(λ K_c) (4.23),
    T_c = λ by default (4.24-4.25); K_c2 by (4.18) unless given (it must stay below the ultimate gain)."""
    if lam <= 0:
        raise ValueError(f"λ must be positive, got {lam}")
    tc = lam if t_c is None else t_c
    k_c = tc / lam
    k2 = optimal_k_c2(t_d) if k_c2 is None else k_c2
    if not 0 < k2 < ultimate_gain(t_d):
        raise ValueError(f"K_c2 = {k2} must be within (0, {ultimate_gain(t_d):.4f}) for t_d = {t_d} s")
    return SmithGains(k_c=k_c, t_c=tc, k_c1=1.0 / (lam * k_c), k_c2=k2)


class CascadeSmith:
    """One axis's cascaded Smith predictor at a fixed control period ``dt``. Its model dead time is
    ``t_m`` (s), or with ``t_m=None`` the measured one: each :meth:`step` is then told its own time and
    when the measurement it is given was captured (one clock), and compares that measurement with the
    model output of that moment, kept for ``horizon_s`` (older captures get the oldest kept)."""

    def __init__(self, gains: SmithGains, *, dt: float, t_m: float | None, horizon_s: float = 10.0) -> None:
        if dt <= 0 or (t_m is not None and t_m < 0) or horizon_s <= 0:
            raise ValueError(f"need dt > 0, t_m >= 0 and horizon_s > 0, got dt={dt}, t_m={t_m}, {horizon_s}")
        self.gains, self.dt, self.t_m = gains, dt, t_m
        self.steps = 0 if t_m is None else round(t_m / dt)
        self._kept = max(2, round(horizon_s / dt) + 1)
        self.reset()

    def reset(self, y0: float = 0.0) -> None:
        """Start from rest at output ``y0`` (the model and its delay line agree with the measurement)."""
        self.model = y0
        self.integral = 0.0
        self.dead_time_s: float | None = self.t_m  # the one the last step used
        self._delayed: deque[float] = deque([y0] * self.steps, maxlen=max(1, self.steps))
        # The measured model's past: (time, model output then), one per step, oldest first.
        self._times: deque[float] = deque(maxlen=self._kept)
        self._past: deque[float] = deque(maxlen=self._kept)

    def model_at(self, t: float) -> float:
        """The model output at time ``t`` (linear between steps; before the first kept step, the oldest;
        at or after the newest, the newest)."""
        times, past = self._times, self._past
        if not times or t <= times[0]:
            return past[0] if past else self.model
        if t >= times[-1]:
            return past[-1]
        i = bisect.bisect_right(times, t)  # times[i - 1] <= t < times[i]
        t0, t1 = times[i - 1], times[i]
        return past[i - 1] + (past[i] - past[i - 1]) * (t - t0) / (t1 - t0)

    def step(
        self, r: float, y: float, *, now: float | None = None, measured_at: float | None = None
    ) -> float:
        """The velocity command for set-point ``r`` given the (dead-time-late) measurement ``y``; with the
        measured dead time, ``now`` is this step's time and ``measured_at`` when ``y`` was captured."""
        g = self.gains
        if self.t_m is None:
            if now is None or measured_at is None:
                raise ValueError("the measured dead time needs now and measured_at at each step")
            self._times.append(now)
            self._past.append(self.model)
            model_delayed = self.model_at(measured_at)
            self.dead_time_s = now - measured_at
        else:
            model_delayed = self._delayed[0] if self.steps else self.model
        eps = y - model_delayed
        e = r - self.model - eps
        self.integral += e * self.dt
        c = g.k_c * (e + self.integral / g.t_c)
        u = g.k_c1 * (c - self.model)
        if self.steps:
            self._delayed.append(self.model)  # the oldest falls out: the model output t_m ago
        self.model += u * self.dt
        return u - g.k_c2 * eps


class PController:
    """The baseline: v = K_p (r - y) on the late measurement (seed: K_p = 0.18)."""

    def __init__(self, k_p: float = 0.18) -> None:
        self.k_p = k_p

    def reset(self, y0: float = 0.0) -> None:
        """Nothing to reset."""

    def step(
        self, r: float, y: float, *, now: float | None = None, measured_at: float | None = None
    ) -> float:
        """``now`` and ``measured_at`` are not needed: the P controller has no model."""
        return self.k_p * (r - y)
