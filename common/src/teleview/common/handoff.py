"""The two ways anything passes between teleview's threads.

- :class:`Latest`: newest wins. One place; a put replaces what was not taken yet (counted in
  :attr:`Latest.overwritten`). For pictures to show, poses to render and wake-ups: a consumer that is
  behind wants the newest, not the backlog.
- :class:`InOrder`: every item, oldest first, bounded. Each may carry a due time (its capture time plus a
  :class:`Delay`), and comes out only once due: a dead time on the wire, the display delay. What does not
  fit pushes the oldest out (counted in :attr:`InOrder.dropped`), or, with ``block``, waits for room.

Both wait on a condition and wake exactly when there is something to take, the due time comes, the delay
changes or they are closed; nothing polls.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

T = TypeVar("T")


class Latest(Generic[T]):
    """The newest item only. :meth:`take` waits for one not taken yet; :meth:`peek` looks without taking.
    :meth:`close` ends every wait (a take then returns None at once); :meth:`reopen` undoes it."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self._fresh = False  # the item has not been taken
        self._closed = False
        self.overwritten = 0  # items replaced before anyone took them

    def put(self, item: T) -> bool:
        """Hold ``item`` in place of the last; True if that one was never taken."""
        with self._cond:
            replaced, self._item, self._fresh = self._fresh, item, True
            self.overwritten += replaced
            self._cond.notify_all()
        return replaced

    def update(self, change: Callable[[T | None], T | None]) -> None:
        """Replace the item by ``change(item)`` as one step (None from ``change``: keep it, unchanged)."""
        with self._cond:
            new = change(self._item)
            if new is not None:
                self.overwritten += self._fresh
                self._item, self._fresh = new, True
                self._cond.notify_all()

    def take(self, timeout: float | None = None) -> T | None:
        """The newest item not taken yet, once there is one (None: ``timeout`` s passed, or closed)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._fresh or self._closed, timeout) or not self._fresh:
                return None
            self._fresh = False
            return self._item

    def peek(self) -> T | None:
        """The newest item, taken or not (None before the first)."""
        with self._cond:
            return self._item

    def clear(self) -> None:
        with self._cond:
            self._item, self._fresh = None, False

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def reopen(self) -> None:
        with self._cond:
            self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed


class Delay:
    """A delay that several queues read (the display delay): :meth:`set` changes it for all of them at
    once, and wakes their waits so that what is now due comes out."""

    def __init__(self, seconds: float = 0.0) -> None:
        self.ns = _delay_ns(seconds)
        self._wakes: list[Callable[[], None]] = []

    @property
    def seconds(self) -> float:
        return self.ns / 1e9

    def set(self, seconds: float) -> None:
        self.ns = _delay_ns(seconds)
        for wake in list(self._wakes):
            wake()

    def wakes(self, wake: Callable[[], None]) -> None:
        """Call ``wake`` whenever the delay changes (a queue that reads it)."""
        self._wakes.append(wake)


def _delay_ns(seconds: float) -> int:
    if not seconds >= 0:
        raise ValueError(f"a delay cannot be negative, got {seconds} s")
    return round(seconds * 1e9)


Limit = int | Callable[[], int] | None


class InOrder(Generic[T]):
    """Items oldest first, each due at its stamp plus ``delay`` (host clock, ns; at once without a stamp).

    ``limit``: the most held, or a function giving it (read at each put: a bound that follows a delay).
    Full, a put pushes the oldest out (returned, counted in :attr:`dropped`), or with ``block`` waits until
    the consumer makes room. ``in_order``: an item stamped no later than the newest held is refused
    (returned, counted in :attr:`refused`). :meth:`close` ends every wait; what is held stays takeable."""

    def __init__(
        self,
        limit: Limit = None,
        *,
        delay: Delay | None = None,
        block: bool = False,
        in_order: bool = False,
        clock: Callable[[], int] = time.time_ns,
        cond: threading.Condition | None = None,
    ) -> None:
        """``cond``: a condition shared with other queues, for one consumer that takes from them all
        (:func:`take_first`)."""
        if isinstance(limit, int) and limit < 1:
            raise ValueError(f"a queue holds at least one item, got a limit of {limit}")
        self._limit, self.delay, self._block, self._in_order = limit, delay or Delay(), block, in_order
        self._clock = clock
        self._cond = cond or threading.Condition()
        self._items: deque[tuple[int, T]] = deque()  # (stamp ns, item)
        self._closed = False
        self.dropped = self.refused = 0
        self.delay.wakes(self.wake)

    @property
    def limit(self) -> int | None:
        return self._limit() if callable(self._limit) else self._limit

    def put(self, item: T, stamp_ns: int | None = None, *, limit: int | None = None) -> list[T]:
        """Hold ``item``, due at ``stamp_ns`` + the delay (None: due at once); what it pushed out, or
        ``[item]`` itself if refused (out of order, or the queue closed while a blocking put waited).
        ``limit``: this item's own bound in place of the queue's."""
        stamp = self._clock() - self.delay.ns if stamp_ns is None else stamp_ns
        with self._cond:
            if self._in_order and self._items and stamp <= self._items[-1][0]:
                self.refused += 1
                return [item]
            most = self.limit if limit is None else limit
            if self._block and most is not None:
                self._cond.wait_for(lambda: len(self._items) < most or self._closed)
                if self._closed:
                    return [item]
            self._items.append((stamp, item))
            pushed = []
            while most is not None and len(self._items) > most:
                pushed.append(self._items.popleft()[1])
            self.dropped += len(pushed)
            self._cond.notify_all()
        return pushed

    def take_due(self, now_ns: int | None = None) -> list[T]:
        """Every item due by ``now_ns`` (default: now), in order, taken out; no wait."""
        with self._cond:
            return self._take_due(self._clock() if now_ns is None else now_ns)

    def take(self, timeout: float | None = None) -> list[T]:
        """Every item due, once at least one is: waits until the oldest falls due, a new one comes, the
        delay changes or the queue closes; [] after ``timeout`` s or once closed and empty of due items."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while True:
                now = self._clock()
                due = self._take_due(now)
                if due or self._closed:
                    return due
                wait = None if not self._items else (self._items[0][0] + self.delay.ns - now) / 1e9
                if deadline is not None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        return []
                    wait = left if wait is None else min(wait, left)
                self._cond.wait(wait)

    def _take_due(self, now_ns: int) -> list[T]:
        taken, cutoff = [], now_ns - self.delay.ns
        while self._items and self._items[0][0] <= cutoff:
            taken.append(self._items.popleft()[1])
        if taken:
            self._cond.notify_all()  # room for a blocked put
        return taken

    def next_due_ns(self) -> int | None:
        with self._cond:
            return self._items[0][0] + self.delay.ns if self._items else None

    def clear(self) -> int:
        """Drop everything held (counted); how many."""
        with self._cond:
            count = len(self._items)
            self._items.clear()
            self.dropped += count
            self._cond.notify_all()
        return count

    def wake(self) -> None:
        """Wake the waits to look again (the delay changed)."""
        with self._cond:
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


def shared_condition() -> threading.Condition:
    """The condition for queues that one consumer takes from together (``InOrder(cond=...)``)."""
    return threading.Condition()


def take_first(queues: Sequence[InOrder[T]]) -> tuple[int, list[T]]:
    """For one consumer of several queues that share a condition: the due items of the first queue, in
    the order given, that has any, once one has (its index, and them); (-1, []) once all are closed.
    Waits as :meth:`InOrder.take` does, for the earliest due time among them."""
    cond = queues[0]._cond
    if any(q._cond is not cond for q in queues):
        raise ValueError("take_first needs queues made with one shared condition")
    with cond:
        while True:
            now = queues[0]._clock()
            for i, queue in enumerate(queues):
                if due := queue._take_due(now):
                    return i, due
            if all(q._closed for q in queues):
                return -1, []
            dues = [q._items[0][0] + q.delay.ns - now for q in queues if q._items]
            cond.wait(min(dues) / 1e9 if dues else None)


def emit_when_due(queue: InOrder[T], emit: Callable[[T], None]) -> None:
    """Hand each item of ``queue`` to ``emit`` as it falls due, until the queue is closed (what is left
    in it then is dropped). The body of a delay line's thread."""
    while not queue.closed:
        for item in queue.take():
            if queue.closed:
                return
            emit(item)
