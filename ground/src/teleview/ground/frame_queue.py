"""The frames of one camera between their arrival and the decoder, held until they are old enough.

A JPEG stands alone, so of the frames due at once the decoder takes only the newest; an H.264/H.265
access unit needs the ones before it, so every one due is handed over, in order. The queue is bounded
(JPEGs: what the display delay needs; access units: more, a few seconds' worth, since losing one costs a
keyframe); what does not fit is dropped from the old end and counted, and the decoder sees the gap.
"""

from __future__ import annotations

from dataclasses import dataclass

from teleview.common import messages
from teleview.common.delay_line import DelayQueue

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
    """One camera's frames not yet decoded, oldest first, on the common :class:`DelayQueue` (its
    delay is the caller's: :meth:`due` takes it). Thread-safe."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._queue: DelayQueue[Received] = DelayQueue(limit=limit)

    def set_limit(self, limit: int) -> None:
        """A new bound (the display delay changed); frames over it go as the next ones come."""
        self.limit = self._queue.limit = limit

    @property
    def dropped(self) -> int:
        return self._queue.dropped

    def put(self, item: Received) -> None:
        """Refused if older than what is already waiting (out of order)."""
        self._queue.put(
            item, item.capture_ns, limit=self.limit + CODED_EXTRA if item.coded else None, in_order=True
        )

    def due(self, now_ns: int, delay_ns: int) -> list[Received]:
        """The frames captured at least ``delay_ns`` ago, in order: every access unit, and of the JPEGs
        only one that is the newest of them all (older JPEGs are discarded)."""
        taken = self._queue.take_due(now_ns - delay_ns)
        return [item for i, item in enumerate(taken) if item.coded or i == len(taken) - 1]
