"""What one page may send the operator server, and how much (rosbridge's ``max_message_size``, and a
rate a stick never needs more than): each message is read here into checked fields, or refused with
the reason the page is told."""

from __future__ import annotations

import json
import math
from collections import deque

#: The page's messages are small JSON objects; anything longer is refused (aiohttp's default is 4 MiB).
MAX_MESSAGE_BYTES = 4096
#: The page sends 20 inputs a second while a key is held, and one per key press: 50 leaves room.
MAX_INPUTS_PER_S = 50
MAX_CONNECTIONS = 16
#: What a viewer's page may send; the rest (inputs, control, a study's runs) is the pilot's.
VIEWER_MESSAGES = frozenset({"painted", "mode", "vehicle", "path", "keyframe"})


class Malformed(ValueError):
    """A message the page should not have sent; its text goes back to the page."""


class InputRate:
    """At most ``limit`` inputs in any one second (a sliding window: a burst of 1,000 lets 50 through)."""

    def __init__(self, limit: int = MAX_INPUTS_PER_S) -> None:
        self.limit = limit
        self._taken: deque[float] = deque(maxlen=limit)

    def take(self, now: float) -> bool:
        """Whether an input at ``now`` (monotonic s) is within the limit; it counts only if it is."""
        if len(self._taken) == self.limit and now - self._taken[0] < 1.0:
            return False
        self._taken.append(now)
        return True


def read_message(data: str) -> dict[str, object]:
    """A page's message as a JSON object with a string ``type``."""
    try:
        msg = json.loads(data)
    except ValueError:
        raise Malformed("not JSON") from None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise Malformed('not a JSON object with a "type"')
    return msg


def number(msg: dict[str, object], field: str, default: float, lo: float, hi: float) -> float:
    """``msg[field]``, a finite number within [lo, hi] (``default`` if absent or null)."""
    value = msg.get(field)
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise Malformed(f"{msg['type']}.{field} must be a number, got {json.dumps(value)[:40]}")
    if not lo <= value <= hi:
        raise Malformed(f"{msg['type']}.{field} must be within [{lo:g}, {hi:g}], got {value:g}")
    return float(value)


def optional_number(msg: dict[str, object], field: str, lo: float, hi: float) -> float | None:
    return None if msg.get(field) is None else number(msg, field, 0.0, lo, hi)


def flag(msg: dict[str, object], field: str, default: bool) -> bool:
    value = msg.get(field, default)
    if not isinstance(value, bool):
        raise Malformed(f"{msg['type']}.{field} must be true or false, got {json.dumps(value)[:40]}")
    return value


def text(msg: dict[str, object], field: str) -> str:
    value = msg.get(field)
    if not isinstance(value, str):
        raise Malformed(f"{msg['type']}.{field} must be a string, got {json.dumps(value)[:40]}")
    return value
