"""A dead time on the wire: items handed in with their capture time come out ``delay_s`` after it, in
order, from a thread of their own. The simulated vision uses it to be as late as a real one."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class DelayLine(Generic[T]):
    def __init__(self, delay_s: float, emit: Callable[[T], None], *, name: str = "delay-line") -> None:
        if delay_s < 0:
            raise ValueError(f"a delay cannot be negative, got {delay_s} s")
        self.delay_ns = round(delay_s * 1e9)
        self._emit = emit
        self._cond = threading.Condition()
        self._queue: deque[tuple[int, T]] = deque()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, item: T, captured_ns: int) -> None:
        """``item`` is emitted at ``captured_ns`` + the delay (host clock), or at once if that is past."""
        with self._cond:
            self._queue.append((captured_ns + self.delay_ns, item))
            self._cond.notify()

    def __len__(self) -> int:
        with self._cond:
            return len(self._queue)

    def _run(self) -> None:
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
