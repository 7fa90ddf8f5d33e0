"""The stick's shaping: a deadzone and an exponential curve, for fine control near the centre."""

from __future__ import annotations

import math


def shape_input(value: float, *, deadzone: float = 0.08, expo: float = 0.5) -> float:
    """Stick value in [-1, 1] with a deadzone and an exponential curve (fine control near the centre)."""
    if not math.isfinite(value):
        return 0.0
    v = max(-1.0, min(1.0, value))
    if abs(v) < deadzone:
        return 0.0
    v = math.copysign((abs(v) - deadzone) / (1 - deadzone), v)
    return (1 - expo) * v + expo * v**3
