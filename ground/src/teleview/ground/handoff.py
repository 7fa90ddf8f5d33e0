"""A one-place handoff between two threads: the display loop composes, an encoder thread encodes and
publishes, so one composite is encoded while the next is composed.

``put`` waits while the place is taken (the encoder is still on the previous composite): nothing is
dropped, and a display loop that outruns its encoder is held back by it — which the pacer then sees.
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class Handoff(Generic[T]):
    """One item at a time from a producer thread to a consumer thread; ``close`` releases both."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self._closed = False

    def put(self, item: T) -> bool:
        """Hand ``item`` over once the place is free; False (and not handed over) if closed meanwhile."""
        with self._cond:
            while self._item is not None and not self._closed:
                self._cond.wait()
            if self._closed:
                return False
            self._item = item
            self._cond.notify_all()
            return True

    def take(self) -> T | None:
        """The next item, once there is one; None once closed (after the last item was taken)."""
        with self._cond:
            while self._item is None and not self._closed:
                self._cond.wait()
            item, self._item = self._item, None
            self._cond.notify_all()
            return item

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
