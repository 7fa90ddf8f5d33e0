"""One page watching (and perhaps steering) a vehicle: what is pending for it, what it has not painted yet."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from aiohttp import web

from teleview.operator.page_limits import InputRate

#: Frames sent to one page and not yet painted there: a page that paints slower than frames come gets the
#: newest frame when it is ready for one, instead of a queue in the socket and the browser.
MAX_IN_FLIGHT = 2
#: A frame not reported painted within this long counts as lost (a page that never reports, a hidden tab).
PAINT_TIMEOUT_S = 1.0


@dataclass
class Viewer:
    name: str
    ws: web.WebSocketResponse
    vehicle: str
    role: str = "viewer"  # or "pilot", who may steer (teleview.operator.page_access): none by default
    predicting: bool = True
    composing: bool = False  # the page composes the view itself (from the video: video_relay)
    sending: bool = False
    pending: dict[str, tuple[bytes, bytes]] = field(default_factory=dict)
    run: Any = None  # the run an observer (the study) keeps for this page; only it reads it
    in_flight: dict[int, float] = field(default_factory=dict)  # composite seq -> when it was sent
    painted: int = 0
    inputs: InputRate = field(default_factory=InputRate)

    def ready(self, now: float) -> bool:
        """Whether the page may take a frame: fewer than ``MAX_IN_FLIGHT`` unpainted (stale ones dropped)."""
        for seq, sent in list(self.in_flight.items()):
            if now - sent > PAINT_TIMEOUT_S:
                del self.in_flight[seq]
        return len(self.in_flight) < MAX_IN_FLIGHT
