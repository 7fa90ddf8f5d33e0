"""Simulated operators for the study. Each sees only the picture on the display (it finds the blue band or
the bullseye's squares by their colour, as a person finds them) and answers with stick rates (deg/s),
which go through the same command path as a person's.

- ``crossover``: the continuous tracker of McRuer & Jex (1967), "A review of quasi-linear pilot models",
  IEEE Trans. HFE-8(3): operator and gimbal together behave as ω_c·e^(-τ_e s)/s near crossover, the
  operator lowering ω_c as the delay it sees grows, to keep a phase margin φ_m (ω_c = (π/2 - φ_m)/τ_e),
  with remnant noise. The delay it sees is measured, not told: the time from its first stick input to
  the first motion on the display.
- ``move-and-wait``: Ferrell (1965), "Remote manipulation with transmission delay", IEEE Trans. HFE-6(1):
  an open-loop move, then waiting until the picture stands still before the next.
- ``high-gain`` / ``low-gain``: crossover trackers with seed 000's two kinds of operator (seed 000 §IV,
  after its ref. 16): the high-gain one faster and sharper, the low-gain one smoother and slower.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from teleview.common.cameras import F64

#: Move-and-wait: how long it waits for a move to show on the display before it plans the next anyway.
MOTION_WAIT_S = 3.0


@dataclass(frozen=True)
class OperatorModel:
    """One model's parameters (the protocol file holds them, with their sources)."""

    name: str
    kind: str = "crossover"  # crossover | move-and-wait
    omega_max: float = 3.0  # rad/s: the most crossover frequency the operator uses
    phase_margin_deg: float = 40.0
    reaction_s: float = 0.2  # the operator's own delay (τ_e without the display's)
    pace_deg_s: float = 2.5  # tracking: how fast it moves along the line
    remnant: float = 0.1  # noise on the stick, relative to its input
    move_deg: float = 2.0  # move-and-wait: how far each open-loop move goes along the line
    still_px: float = 0.3  # move-and-wait: the picture counts as still under this shift between frames


def find_blue(image: np.ndarray) -> np.ndarray:
    """Where the picture shows the tasks' blue (the desired band, the desired square), also as a JPEG's
    halved chroma leaves it: a small square's blue, (220, 90, 20) in BGR, comes out as about (140, 100,
    65) from the live services' two JPEG codings; the bridge's steel and rust never pass."""
    b, g, r = (image[..., i].astype(np.int16) for i in range(3))
    return np.asarray((b > 100) & (b - r > 50) & (b - g > 25))


@dataclass
class Operator:
    """A model at work on one run: it looks at each displayed picture and moves the stick."""

    model: OperatorModel
    focal_px: float  # the display's, to turn pixels into angles
    rng: np.random.Generator
    task: str = "tracking"
    started: float | None = None
    seen_delay_s: float | None = None
    first: np.ndarray | None = None
    last: np.ndarray | None = None
    move_until: float = -math.inf
    reversals: int = 0
    _last_sign: float = 0.0
    _stick: tuple[float, float] = (0.0, 0.0)
    _stick_plan: tuple[float, float] = (0.0, 0.0)
    planned: bool = False
    waited_s: float = 0.0
    looked_at: float | None = None
    saw_motion: bool = False
    still_looks: int = 0

    def compensation(self) -> float:
        """How much the operator had to adapt (0: not at all, 1: wholly): a tracker's gain lowered from
        its most, a move-and-wait operator's share of the run spent waiting."""
        if self.model.kind == "move-and-wait":
            elapsed = (self.looked_at or 0.0) - (self.started or 0.0)
            return self.waited_s / elapsed if elapsed > 0 else 0.0
        return 1.0 - self._gain() / self.model.omega_max

    def _gain(self) -> float:
        """ω_c (1/s) for the delay it has seen: phase margin kept, at most ``omega_max``."""
        tau = self.model.reaction_s + (self.seen_delay_s if self.seen_delay_s is not None else 1.0)
        return min(self.model.omega_max, (math.pi / 2 - math.radians(self.model.phase_margin_deg)) / tau)

    def _shift(self, grey: np.ndarray, before: np.ndarray | None) -> float:
        if before is None:
            return 0.0
        (dx, dy), _ = cv2.phaseCorrelate(before.astype(np.float32), grey.astype(np.float32))
        return math.hypot(dx, dy)

    def _watch_delay(self, grey: np.ndarray, t: float) -> None:
        """The display's delay as the operator learns it: its first input, then the first motion seen."""
        if self.seen_delay_s is None and self.started is not None and self._shift(grey, self.first) > 1.0:
            self.seen_delay_s = t - self.started

    def look(self, image: np.ndarray, t: float) -> tuple[float, float]:
        """The stick (yaw, pitch rates in deg/s) after seeing ``image`` at time ``t`` (s into the run)."""
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        step = 0.0 if self.looked_at is None else t - self.looked_at
        self.looked_at = t
        if self.first is None:
            self.first, self.started = grey, t
        self._watch_delay(grey, t)
        moved = self._shift(grey, self.last)
        self.last = grey
        error = self._error(image)
        if self.model.kind == "move-and-wait":
            yaw, pitch = self._move_and_wait(error, moved, t)
            if t >= self.move_until and yaw == pitch == 0.0:
                self.waited_s += step
        else:
            yaw, pitch = self._track(error)
        noise = self.rng.normal(0.0, self.model.remnant, 2) * (abs(yaw) + abs(pitch) + 0.2)
        stick = (yaw + float(noise[0]), pitch + float(noise[1]))
        sign = math.copysign(1.0, stick[1]) if abs(stick[1]) > 0.5 else 0.0
        if sign and self._last_sign and sign != self._last_sign:
            self.reversals += 1
        self._last_sign = sign or self._last_sign
        self._stick = stick
        return stick

    def _error(self, image: np.ndarray) -> tuple[float, float] | None:
        """Where the target is from the red dot (the picture's centre), degrees (right, down); None when
        it is not in sight."""
        blue = find_blue(image)
        h, w = blue.shape
        cx, cy = (w - 1) / 2, (h - 1) / 2
        if self.task == "tracking":
            ahead = max(2, w // 40)
            rows = np.nonzero(blue[:, int(cx) : int(cx) + ahead].any(axis=1))[0]
            if len(rows) == 0:
                return None
            return 0.0, math.degrees(math.atan2(float(np.median(rows)) - cy, self.focal_px))
        ys, xs = np.nonzero(blue)
        if len(xs) < 10:
            return None
        return (
            math.degrees(math.atan2(float(xs.mean()) - cx, self.focal_px)),
            math.degrees(math.atan2(float(ys.mean()) - cy, self.focal_px)),
        )

    def _track(self, error: tuple[float, float] | None) -> tuple[float, float]:
        gain = self._gain()  # 1/s: a rate in deg/s per degree of error
        if self.task == "tracking":
            if error is None:  # the band is not at the dot: move on along it and look again
                return self.model.pace_deg_s, 0.0
            slow = 1.0 / (1.0 + abs(error[1]) / 2.0)  # far off the band: slow down to get back on it
            return self.model.pace_deg_s * slow, -gain * error[1]
        if error is None:  # the bullseye is not in sight: towards where it was said to be
            return 0.0, 0.0
        return gain * error[0], -gain * error[1]

    def _move_and_wait(
        self, error: tuple[float, float] | None, moved: float, t: float
    ) -> tuple[float, float]:
        """Open-loop moves, each planned from one picture; after each, hands off until the picture has
        shown the move (or ``MOTION_WAIT_S`` passed) and then stood still for two looks."""
        still = self.model.still_px
        if moved > still:
            self.saw_motion, self.still_looks = True, 0
        if t < self.move_until:
            return self._stick_plan
        if self.planned:
            if moved > still or (not self.saw_motion and t - self.move_until < MOTION_WAIT_S):
                return 0.0, 0.0
            self.still_looks += 1
            if self.still_looks < 2:
                return 0.0, 0.0
        self.saw_motion, self.still_looks, self.planned = False, 0, True
        return self._plan(error, t)

    def _plan(self, error: tuple[float, float] | None, t: float) -> tuple[float, float]:
        """The next open-loop move, its size off by the remnant (one draw per move: a hand's error)."""
        rate = 3 * self.model.pace_deg_s if self.task == "tracking" else 8.0
        scale = 1.0 + self.rng.normal(0.0, self.model.remnant, 2)
        if self.task == "tracking":
            duration = self.model.move_deg / rate
            across = 0.0 if error is None else error[1]
            self._stick_plan = (rate * scale[0], -across / duration * scale[1])
        else:
            distance = 0.0 if error is None else math.hypot(*error)
            if error is None or distance < 0.1:  # on the bullseye (or nothing seen): hold still
                self.planned = False
                return 0.0, 0.0
            duration = distance / rate
            self._stick_plan = (error[0] / duration * scale[0], -error[1] / duration * scale[1])
        self.move_until = t + duration
        return self._stick_plan


def as_array(path: list[tuple[float, float, float]]) -> F64:
    return np.asarray(path, np.float64).reshape(-1, 3)
