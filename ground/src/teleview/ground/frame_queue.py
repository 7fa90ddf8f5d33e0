"""The frames of one camera between their arrival and the decoder, held until they are as old as the
display delay: an :class:`~teleview.common.handoff.InOrder` that reads the ground's one
:class:`~teleview.common.handoff.Delay`.

A JPEG stands alone, so of the frames due at once the decoder takes only the newest; an H.264/H.265
access unit needs the ones before it, so every one due is handed over, in order. The queue is bounded
(JPEGs: what the display delay needs; access units: more, a few seconds' worth, since losing one costs a
keyframe); what does not fit is dropped from the old end and counted, and the decoder sees the gap. A
frame captured no later than one already waiting is refused (out of order).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from teleview.common import messages
from teleview.common.handoff import Delay, InOrder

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


FrameQueue = InOrder[Received]


def frame_queue(delay: Delay, cond: threading.Condition | None = None) -> FrameQueue:
    """A camera's queue, bounded by what ``delay`` needs (read at each frame: the delay may change);
    ``cond``: shared with the other cameras' queues, which one decode thread takes from."""
    return InOrder(lambda: queue_limit(delay.seconds), delay=delay, in_order=True, cond=cond)


def queue_limit(delay_s: float) -> int:
    """How many frames of a camera may wait to be shown: a delay's worth at 60 fps, and half again."""
    return max(4, math.ceil(delay_s * 60 * 1.5) + 4)


def put_frame(queue: FrameQueue, item: Received) -> None:
    """``item`` waits for its due time; an access unit may wait among :data:`CODED_EXTRA` more."""
    limit = queue.limit
    queue.put(item, item.capture_ns, limit=limit + CODED_EXTRA if item.coded and limit else None)


def to_decode(items: list[Received]) -> list[Received]:
    """Of frames due at once, every access unit, and of the JPEGs only one that is the newest of them
    all (older JPEGs are discarded)."""
    return [item for i, item in enumerate(items) if item.coded or i == len(items) - 1]
