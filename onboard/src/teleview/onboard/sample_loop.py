"""A simulated device's sample clock: its step, at a fixed rate, on a thread of its own."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class SampleLoop:
    """Calls ``step(dt_s)`` ``rate_hz`` times a second (``dt_s``: the time since the last call) from a
    thread named ``name``, from :meth:`start` until :meth:`close`."""

    def __init__(self, name: str, rate_hz: float, step: Callable[[float], None]) -> None:
        self.name, self.period_s, self.step = name, 1.0 / rate_hz, step
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last = time.monotonic()
        next_tick = last
        while not self._stop.is_set():
            next_tick += self.period_s
            if self._stop.wait(max(0.0, next_tick - time.monotonic())):  # the sample clock
                break
            now = time.monotonic()
            self.step(now - last)
            last = now

    def close(self) -> None:
        """Stop; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
