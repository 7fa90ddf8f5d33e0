"""NTP-style clock offset and round-trip estimation with a minimum-RTT filter.

Each exchange gives four times: the client's send ``t0`` and receive ``t3`` (client clock), and the
server's receive ``t1`` and reply ``t2`` (server clock). With a symmetric path,
``offset = ((t1 - t0) + (t2 - t3)) / 2`` and ``rtt = (t3 - t0) - (t2 - t1)``. Queueing only ever adds
delay, so the exchanges with the smallest RTT in a recent window carry the least error; the estimate is
the mean offset of the ``best`` of them, which also averages out what asymmetry they still have. An exchange
with round trip ``rtt`` can be off by up to ``rtt / 2``, so of those only the ones whose round trip is near
the smallest (``<= 2 x smallest + RTT_SLACK_NS``) count: in a busy first second, one quick exchange among
slow ones is worth more than their mean.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

from teleview.common import messages

if TYPE_CHECKING:
    import zenoh

#: How much longer than twice the smallest round trip an exchange's may be and still count.
RTT_SLACK_NS = 1_000_000


@dataclass(frozen=True)
class Exchange:
    offset_ns: float
    rtt_ns: int
    at_ns: int


class ClockOffsetEstimator:
    """Offset of a remote clock (remote - local) from timed exchanges, over the last ``window`` of them."""

    def __init__(self, *, window: int = 128, best: int = 8) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if not 1 <= best <= window:
            raise ValueError(f"best must be in 1..window, got {best}")
        self._window: deque[Exchange] = deque(maxlen=window)
        self._best = best
        self.rejected = 0

    def add(self, t0: int, t1: int, t2: int, t3: int) -> bool:
        """Record one exchange; False (and counted) if its times are inconsistent."""
        rtt = (t3 - t0) - (t2 - t1)
        if t3 < t0 or t2 < t1 or rtt < 0:
            self.rejected += 1
            return False
        self._window.append(Exchange(((t1 - t0) + (t2 - t3)) / 2, rtt, t3))
        return True

    @property
    def best_count(self) -> int:
        """How many of the lowest-RTT exchanges the estimate averages (at most)."""
        return self._best

    def __len__(self) -> int:
        return len(self._window)

    def best(self) -> list[Exchange]:
        """The lowest-RTT exchanges of the window that the estimate uses, lowest first."""
        best = sorted(self._window, key=lambda e: e.rtt_ns)[: self._best]
        if not best:
            return best
        limit = 2 * best[0].rtt_ns + RTT_SLACK_NS
        return [e for e in best if e.rtt_ns <= limit]

    @property
    def offset_ns(self) -> float | None:
        best = self.best()
        return None if not best else sum(e.offset_ns for e in best) / len(best)

    @property
    def rtt_ns(self) -> int | None:
        """The smallest round trip in the window."""
        best = self.best()
        return None if not best else best[0].rtt_ns

    @property
    def error_ns(self) -> int | None:
        """How far the estimate can be from the true offset: half the longest round trip it uses."""
        best = self.best()
        return None if not best else best[-1].rtt_ns // 2

    def to_local(self, remote_ns: int) -> int:
        """A remote timestamp on the local clock (unchanged until the first exchange)."""
        offset = self.offset_ns
        return remote_ns if offset is None else round(remote_ns - offset)


def answer_clock_query(query: zenoh.Query, rejected: Counter[str], boot_id: str = "") -> None:
    """The server's side of an exchange (the onboard ``clock`` queryable): its receive and reply times
    with the client's send time handed back, and its boot id; a request it cannot read is counted in
    ``rejected``."""
    received = time.time_ns()
    sent = 0
    payload = query.payload
    if payload is not None:
        try:
            sent = messages.decode(payload.to_bytes(), messages.ClockRequest).sent_ns
        except messages.MessageError as exc:
            rejected[f"clock_{exc.reason}"] += 1
    reply = messages.ClockReply(
        request_sent_ns=sent, received_ns=received, replied_ns=time.time_ns(), boot_id=boot_id
    )
    query.reply(query.key_expr, messages.encode(reply))


#: How often a :class:`RemoteClock` asks: quickly until the estimate has its fill, then steadily (s).
CLOCK_START_S = 0.05
CLOCK_PERIOD_S = 0.5
CLOCK_TIMEOUT_S = 5.0


class RemoteClock:
    """A remote service's clock (its ``clock`` queryable), as a client that stamps or maps times by it
    needs it: the offset estimate and the service's boot id, kept up by :meth:`loop`."""

    def __init__(self, key: str, estimator: ClockOffsetEstimator | None = None) -> None:
        """``estimator``: one a caller maps times with itself (the ground's ingest), else a new one."""
        self.key = key
        # Not ``estimator or ...``: an empty estimator has length 0 and is falsy.
        self.estimator = ClockOffsetEstimator() if estimator is None else estimator
        self.boot_id = ""
        self._answered = threading.Event()

    def period_s(self) -> float:
        return CLOCK_START_S if len(self.estimator) < self.estimator.best_count else CLOCK_PERIOD_S

    def exchange(self, session: zenoh.Session) -> None:
        """One timed exchange; :class:`messages.MessageError` for a reply it cannot read, ``zenoh.ZError``
        for a query that failed."""
        t0 = time.time_ns()
        request = messages.encode(messages.ClockRequest(sent_ns=t0))
        for reply in session.get(self.key, payload=request, timeout=CLOCK_TIMEOUT_S):
            t3 = time.time_ns()
            if reply.ok is None:
                continue
            r = messages.decode(reply.ok.payload.to_bytes(), messages.ClockReply)
            if r.request_sent_ns == t0 and self.estimator.add(t0, r.received_ns, r.replied_ns, t3):
                self.boot_id = r.boot_id
                self._answered.set()

    def loop(self, session: zenoh.Session, stop: threading.Event, errors: Counter[str]) -> None:
        """Exchanges until ``stop``; what fails is counted in ``errors`` and tried again."""
        import zenoh  # noqa: PLC0415 - this module is imported where Zenoh is not

        while not stop.wait(self.period_s()):
            try:
                self.exchange(session)
            except messages.MessageError as exc:
                errors[f"clock_{exc.reason}"] += 1
            except zenoh.ZError:
                errors["clock_query"] += 1

    def wait(self, timeout_s: float) -> bool:
        """Until the remote answered once (its boot id is known)."""
        return self._answered.wait(timeout_s)

    def reach(self, session: zenoh.Session, timeout_s: float) -> bool:
        """Exchanges until the remote has answered once, asking again every 0.1 s (a new session's
        queries reach it once the routes are in; a command signed before that names no boot, and is
        refused as another boot's); False if it has not within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not self._answered.is_set():
            if time.monotonic() >= deadline:
                return False
            self.exchange(session)
            self._answered.wait(0.1)  # the next query, if this one found no queryable yet
        return True

    def now_ns(self) -> int:
        """Now on the remote's clock (this host's until an exchange gave the offset)."""
        offset = self.estimator.offset_ns
        return time.time_ns() + (0 if offset is None else round(offset))
