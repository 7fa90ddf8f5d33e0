"""One source's pipeline, as the onboard cameras and the servo cell's stereo camera share it: a capture
thread, an encoder thread, an optional delay line, then the publisher.

Capture and encoding run on their own threads so a slow encoder never delays a capture stamp. Between
them an :class:`~teleview.common.handoff.InOrder` keeps only the newest capture (a pushed-out one counts as
a drop; a subclass may let more wait, as access units a device coded itself must); the delay line, which
holds what was encoded back by a fixed time, is one too, bounded. A source that cannot be opened or fails is
opened again with exponential backoff (from the first failure; once it delivers again, the next
failure starts afresh); other streams are not affected.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Generic, Protocol, TypeVar

from teleview.common.handoff import Delay, InOrder, emit_when_due
from teleview.common.priority import run_as_bulk

F = TypeVar("F")  # what the source captures
E = TypeVar("E")  # what the encoder makes of it
F_co = TypeVar("F_co", covariant=True)

BACKOFF_START_S = 0.5
BACKOFF_MAX_S = 8.0


class Source(Protocol[F_co]):
    """A device a stream reads: opened, read from one thread, woken by ``stop`` from another, released."""

    def connect(self) -> None: ...
    def read(self) -> F_co | None: ...  # None: stopped, or a recording came to its end
    def stop(self) -> None: ...
    def disconnect(self) -> None: ...


class CaptureStream(Generic[F, E]):
    """Runs one source until :meth:`stop`: ``open_source()`` makes it (again after a failure), ``encode``
    turns a capture into what ``publish`` takes (None: nothing to publish), ``errors`` are the source's
    failures. ``delay_s`` > 0 holds each encoded item until ``captured_ns(item)`` + ``delay_s``, at most
    ``delay_limit`` of them; ``label`` names the source in the log lines of its state."""

    def __init__(
        self,
        name: str,
        open_source: Callable[[], Source[F]],
        encode: Callable[[F], E | None],
        publish: Callable[[E], None],
        *,
        captured_ns: Callable[[E], int],
        errors: tuple[type[Exception], ...],
        delay_s: float = 0.0,
        delay_limit: int | None = None,
        nice: int = 0,
        backoff_s: tuple[float, float] = (BACKOFF_START_S, BACKOFF_MAX_S),
        log: logging.Logger | None = None,
        label: str = "camera",
    ) -> None:
        self.name, self.nice, self.delay_s = name, nice, delay_s
        self._open, self._encode_one, self.publish = open_source, encode, publish
        self._captured_ns, self._errors = captured_ns, errors
        self._captures: InOrder[F] = InOrder(limit=1)  # to the encoder thread: the newest only
        self._delay_limit, self._backoff_s = delay_limit, backoff_s
        self._log, self._label = log or logging.getLogger("teleview.stream"), label
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._delay_line: InOrder[E] | None = None
        self.source: Source[F] | None = None  # the open source, while there is one
        self.state = "starting"
        self.captured = self.published = self.drops = self.errors = self.reconnects = 0
        self._wait_s = 0.0  # before the next attempt to open the source
        self.first_frame = threading.Event()
        self.ended = threading.Event()

    def start(self) -> None:
        roles = [(self._capture_loop, "capture"), (self._encode_loop, "encode")]
        if self.delay_s > 0:
            self._delay_line = InOrder(self._delay_limit, delay=Delay(self.delay_s))
            roles.append((self._delay_loop, "delay"))
        for target, role in roles:
            thread = threading.Thread(target=target, name=f"{self.name}-{role}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def stop(self, timeout: float = 5.0) -> None:
        self.request_stop()
        self.join(timeout)

    def request_stop(self) -> None:
        """Wake every thread of the stream to end, without waiting: a service stopping several streams
        asks them all first, then :meth:`join` s each, so their ends overlap."""
        self._stop.set()
        source = self.source
        if source is not None:
            source.stop()
        self._captures.close()

    def join(self, timeout: float = 5.0) -> None:
        for thread in self._threads[:2]:
            thread.join(timeout)
        if self._delay_line is not None:
            self._delay_line.close()  # what it still holds is dropped, as a stopped source's last items
        for thread in self._threads[2:]:
            thread.join(timeout)

    @property
    def stopping(self) -> threading.Event:
        return self._stop

    def set_state(self, state: str) -> None:
        if state != self.state:
            self._log.info("%s %s: %s", self._label, self.name, state)
            self.state = state

    def count_drop(self) -> None:
        with self._lock:
            self.drops += 1

    def _delay_loop(self) -> None:
        assert self._delay_line is not None
        run_as_bulk(self.nice)
        emit_when_due(self._delay_line, self._emit)

    def _capture_loop(self) -> None:
        run_as_bulk(self.nice)  # video yields the CPU to commands and attitude
        try:
            self._capture()
        finally:
            self.ended.set()

    def _connected(self) -> Source[F] | None:
        """The source, opened, after the wait the backoff asks for (none at first); None once stopping."""
        while not self._stop.is_set():
            if self._wait_s > 0 and self._stop.wait(self._wait_s):
                return None
            try:
                source = self._open()
                self.source = source
                source.connect()
            except self._errors as exc:
                self._failed(f"unavailable ({exc})")
                continue
            return source
        return None

    def _failed(self, why: str) -> None:
        """Count a failure and wait longer before the next attempt (reset once a capture comes)."""
        self.errors += 1
        start, most = self._backoff_s
        self._wait_s = start if self._wait_s == 0 else min(self._wait_s * 2, most)
        self.set_state(f"{why}; retrying in {self._wait_s:.1f} s")

    def _capture(self) -> None:
        first = True
        while not self._stop.is_set():
            source = self._connected()
            if source is None:
                return
            if not first:
                self.reconnects += 1
            first = False
            self.set_state("streaming")
            try:
                while not self._stop.is_set():
                    item = source.read()
                    if item is None:
                        if not self._stop.is_set():
                            self.set_state("finished")
                        return
                    self._wait_s = 0.0  # it delivers: a later failure starts the backoff afresh
                    self.captured += 1
                    for _ in range(self._hand_over(item)):
                        self.count_drop()
            except self._errors as exc:
                self._failed(f"failed ({exc})")
            finally:
                source.disconnect()
                self.source = None

    def _hand_over(self, item: F) -> int:
        """Give a capture to the encoder thread; how many captures that dropped (the newest wins)."""
        return len(self._captures.put(item))

    def _encode_loop(self) -> None:
        run_as_bulk(self.nice)
        while not self._stop.is_set() and (items := self._captures.take()):
            for item in items:
                encoded = self._encode_one(item)
                if encoded is None:
                    continue
                if self._delay_line is not None:
                    for _ in self._delay_line.put(encoded, self._captured_ns(encoded)):
                        self.count_drop()
                else:
                    self._emit(encoded)

    def _emit(self, item: E) -> None:
        self.publish(item)
        self.published += 1
        self.first_frame.set()
