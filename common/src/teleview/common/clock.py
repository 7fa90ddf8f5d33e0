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


def answer_clock_query(query: zenoh.Query, rejected: Counter[str]) -> None:
    """The server's side of an exchange (the onboard ``clock`` queryable): its receive and reply times
    with the client's send time handed back; a request it cannot read is counted in ``rejected``."""
    received = time.time_ns()
    sent = 0
    payload = query.payload
    if payload is not None:
        try:
            sent = messages.decode(payload.to_bytes(), messages.ClockRequest).sent_ns
        except messages.MessageError as exc:
            rejected[f"clock_{exc.reason}"] += 1
    reply = messages.ClockReply(request_sent_ns=sent, received_ns=received, replied_ns=time.time_ns())
    query.reply(query.key_expr, messages.encode(reply))
