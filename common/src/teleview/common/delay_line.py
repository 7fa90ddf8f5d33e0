"""A dead time on the wire: items handed in with their capture time come out ``delay_s`` after it, in
order. :class:`DelayQueue` holds them (bounded, oldest dropped first) for a consumer that takes what is due
when it is ready — the ground's decoders (:class:`teleview.ground.frame_queue.FrameQueue`);
:class:`DelayLine` adds a thread that emits each as it falls due — the simulated vision (as late as a real
one), a simulated camera's stream (as late as the configured link), the stereo source."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class DelayQueue(Generic[T]):
    """Items and the time each falls due, oldest first; at most ``limit`` (the oldest go first, and are
    counted in :attr:`dropped`). Thread-safe; no thread of its own."""

    def __init__(self, delay_s: float = 0.0, *, limit: int | None = None) -> None:
        if delay_s < 0:
            raise ValueError(f"a delay cannot be negative, got {delay_s} s")
        if limit is not None and limit < 1:
            raise ValueError(f"a delay line holds at least one item, got a limit of {limit}")
        self.delay_ns = round(delay_s * 1e9)
        self.limit, self.dropped = limit, 0
        self._lock = threading.Lock()
        self._items: deque[tuple[int, T]] = deque()

    def put(self, item: T, captured_ns: int, *, limit: int | None = None, in_order: bool = False) -> list[T]:
        """Hold ``item`` until ``captured_ns`` + the delay; what that pushed out of a full queue is returned
        (``limit``: this item's own bound instead of the queue's). With ``in_order``, an item captured no
        later than the newest held is refused (returned, and counted as dropped)."""
        due_ns, most = captured_ns + self.delay_ns, self.limit if limit is None else limit
        with self._lock:
            if in_order and self._items and due_ns <= self._items[-1][0]:
                self.dropped += 1
                return [item]
            self._items.append((due_ns, item))
            dropped = []
            while most is not None and len(self._items) > most:
                dropped.append(self._items.popleft()[1])
            self.dropped += len(dropped)
        return dropped

    def take_due(self, now_ns: int) -> list[T]:
        """Every item due by ``now_ns``, in order, taken out."""
        with self._lock:
            taken = []
            while self._items and self._items[0][0] <= now_ns:
                taken.append(self._items.popleft()[1])
        return taken

    def next_due_ns(self) -> int | None:
        with self._lock:
            return self._items[0][0] if self._items else None

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


class DelayLine(DelayQueue[T]):
    """A :class:`DelayQueue` with a thread that hands each item to ``emit`` when it falls due. ``limit``:
    the most items held (the oldest goes, and ``on_drop`` hears of it); ``on_start`` runs first on the
    line's thread (to set its priority)."""

    def __init__(
        self,
        delay_s: float,
        emit: Callable[[T], None],
        *,
        name: str = "delay-line",
        limit: int | None = None,
        on_drop: Callable[[T], None] | None = None,
        on_start: Callable[[], None] | None = None,
    ) -> None:
        super().__init__(delay_s, limit=limit)
        self._emit, self._on_drop, self._on_start = emit, on_drop, on_start
        self._wake = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, item: T, captured_ns: int, *, limit: int | None = None, in_order: bool = False) -> list[T]:
        """``item`` is emitted at ``captured_ns`` + the delay (host clock), or at once if that is past."""
        dropped = super().put(item, captured_ns, limit=limit, in_order=in_order)
        with self._wake:
            self._wake.notify()
        if self._on_drop is not None:
            for old in dropped:
                self._on_drop(old)
        return dropped

    def _run(self) -> None:
        if self._on_start is not None:
            self._on_start()
        while True:
            with self._wake:
                while not self._stop:
                    due_ns = self.next_due_ns()
                    if due_ns is not None and due_ns <= time.time_ns():
                        break
                    wait_s = (due_ns - time.time_ns()) / 1e9 if due_ns is not None else 0.5
                    self._wake.wait(max(0.0, min(wait_s, 0.5)))  # until the next is due, or a new one
                if self._stop:
                    return
            for item in self.take_due(time.time_ns()):
                self._emit(item)

    def close(self) -> None:
        """Stop; what is still in the line is dropped."""
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._thread.join(2.0)
