"""A dead time on the wire: items handed in with their capture time come out ``delay_s`` after it, in
order, from a thread of their own. The simulated vision uses it to be as late as a real one; a simulated
camera's stream uses it to deliver its frames as late as the configured link would."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class DelayLine(Generic[T]):
    """``limit``: the most items held (the oldest goes, and ``on_drop`` hears of it); ``on_start`` runs
    first on the line's thread (to set its priority)."""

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
        if delay_s < 0:
            raise ValueError(f"a delay cannot be negative, got {delay_s} s")
        if limit is not None and limit < 1:
            raise ValueError(f"a delay line holds at least one item, got a limit of {limit}")
        self.delay_ns = round(delay_s * 1e9)
        self.limit, self.dropped = limit, 0
        self._emit, self._on_drop, self._on_start = emit, on_drop, on_start
        self._cond = threading.Condition()
        self._queue: deque[tuple[int, T]] = deque()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, item: T, captured_ns: int) -> None:
        """``item`` is emitted at ``captured_ns`` + the delay (host clock), or at once if that is past."""
        dropped = []
        with self._cond:
            self._queue.append((captured_ns + self.delay_ns, item))
            while self.limit is not None and len(self._queue) > self.limit:
                dropped.append(self._queue.popleft()[1])
                self.dropped += 1
            self._cond.notify()
        if self._on_drop is not None:
            for old in dropped:
                self._on_drop(old)

    def __len__(self) -> int:
        with self._cond:
            return len(self._queue)

    def _run(self) -> None:
        if self._on_start is not None:
            self._on_start()
        while True:
            with self._cond:
                while not self._stop and (not self._queue or self._queue[0][0] > time.time_ns()):
                    wait_s = (self._queue[0][0] - time.time_ns()) / 1e9 if self._queue else 0.5
                    self._cond.wait(max(0.0, min(wait_s, 0.5)))  # until the next is due, or a new one
                if self._stop:
                    return
                _, item = self._queue.popleft()
            self._emit(item)

    def close(self) -> None:
        """Stop; what is still in the line is dropped."""
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(2.0)
