"""The frames of one camera between their arrival and the decoder, held until they are old enough.

A JPEG stands alone, so of the frames due at once the decoder takes only the newest; an H.264/H.265
access unit needs the ones before it, so every one due is handed over, in order. The queue is bounded
(JPEGs: what the display delay needs; access units: more, a few seconds' worth, since losing one costs a
keyframe); what does not fit is dropped from the old end and counted, and the decoder sees the gap.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

from teleview.common import messages

#: How many more access units than JPEG frames a queue holds (4 s at 30 fps).
CODED_EXTRA = 120


@dataclass(frozen=True)
class Received:
    header: messages.FrameHeader
    capture_ns: int  # ground clock
    data: bytes  # a JPEG or one access unit
    publish_ns: int = 0  # onboard publication, ground clock
    arrival_ns: int = 0

    @property
    def coded(self) -> bool:
        return self.header.codec != "jpeg"


class FrameQueue:
    """One camera's frames not yet decoded, oldest first. Thread-safe."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._items: deque[Received] = deque()
        self._lock = threading.Lock()
        self.dropped = 0

    def put(self, item: Received) -> None:
        with self._lock:
            if self._items and item.capture_ns <= self._items[-1].capture_ns:
                self.dropped += 1  # older than what is already waiting: out of order
                return
            while len(self._items) >= (self.limit + CODED_EXTRA if item.coded else self.limit):
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)

    def due(self, now_ns: int, delay_ns: int) -> list[Received]:
        """The frames captured at least ``delay_ns`` ago, in order: every access unit, and of the JPEGs
        only one that is the newest of them all (older JPEGs are discarded)."""
        with self._lock:
            taken: list[Received] = []
            while self._items and self._items[0].capture_ns <= now_ns - delay_ns:
                taken.append(self._items.popleft())
        return [item for i, item in enumerate(taken) if item.coded or i == len(taken) - 1]
