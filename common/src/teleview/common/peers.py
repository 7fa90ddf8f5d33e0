"""Whether a service has reached the peers it connects to (its ``--connect`` endpoints).

A session starts even when nobody listens at its endpoints yet, and Zenoh keeps trying in the background
(:mod:`teleview.common.session`), so without this a service that will never see a peer looks the same as
one that works. :class:`PeerWatch` follows the session's links (Zenoh's link events and
``session.info``): it logs once when the peer at an endpoint is reached or lost, says every few seconds
which endpoints it is still waiting for, and gives the state for the service's health.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Sequence
from typing import Any

import zenoh

from teleview.common.session import Endpoint, parse_endpoint
from teleview.common.tls_check import Identity, no_router_reason

#: How often a service waiting for a peer says so.
REMINDER_PERIOD_S = 3.0


class PeerWatch:
    """Follows the peers at ``connect`` of ``session``; :meth:`start` it after the session opens and
    :meth:`close` it before the session closes. ``name`` starts each log line (``"ground uav1"``)."""

    def __init__(
        self,
        session: zenoh.Session,
        connect: Sequence[str],
        *,
        name: str,
        log: logging.Logger,
        reminder_s: float = REMINDER_PERIOD_S,
        tls: Identity | None = None,
        client: bool = False,
    ) -> None:
        """``tls``: the certificate the session presents (said in health, and why there may be no
        router); ``client``: a client of a router, which has no session without one."""
        self.session = session
        self.endpoints = list(connect)
        self.name = name
        self.log = log
        self.reminder_s = reminder_s
        self.tls = tls
        self.client = client
        self._parsed = {e: parse_endpoint(e, role="connect") for e in self.endpoints}
        self._addresses: dict[str, set[str]] = {}  # endpoint -> the addresses its host resolves to
        self._reached: dict[str, bool] = dict.fromkeys(self.endpoints, False)
        self._since = time.monotonic()  # when the current wait began
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._listener: Any = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if not self.endpoints:
            return  # a service that only listens waits for nobody
        self._listener = self.session.info.declare_link_events_listener(
            lambda _event: self._wake.set(), history=True
        )
        self._thread = threading.Thread(target=self._run, name="peer-watch", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._closed.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._listener is not None:
            self._listener.undeclare()
            self._listener = None

    def waiting(self) -> list[str]:
        """The endpoints whose peer has not been reached (or has been lost)."""
        with self._lock:
            return [e for e, reached in self._reached.items() if not reached]

    def health(self) -> dict[str, float | int | str]:
        """For a Health message: peers connected, and which endpoints are waited for since how long."""
        waiting = self.waiting()
        info = self.session.info
        routers = len(list(info.routers_zid()))
        extra: dict[str, float | int | str] = {}
        if self.tls is not None:
            extra["tls"] = self.tls.status()
        if self.client:
            extra["routers"] = routers
            extra["problem"] = "" if routers else no_router_reason(self.tls, self.endpoints)
        return {
            **extra,
            "connected": len(list(info.peers_zid())) + routers,
            "connect": ", ".join(self.endpoints),
            "reached": len(self.endpoints) - len(waiting),
            "waiting_for": ", ".join(waiting),
            "waiting_s": round(time.monotonic() - self._since, 1) if waiting else 0.0,
        }

    def _run(self) -> None:
        next_reminder = time.monotonic() + self.reminder_s
        while not self._closed.is_set():
            # A link came or went, or it is time to say again what we are waiting for.
            self._wake.wait(max(0.0, next_reminder - time.monotonic()))
            self._wake.clear()
            if self._closed.is_set():
                return
            now = time.monotonic()
            if self._update():
                next_reminder = now + self.reminder_s  # the change was just logged
            elif now >= next_reminder:
                waiting = self.waiting()
                if waiting:
                    self.log.info(
                        "%s: waiting for a peer at %s (%.0f s)%s",
                        self.name,
                        ", ".join(waiting),
                        now - self._since,
                        f": {no_router_reason(self.tls, waiting)}" if self.client else "",
                    )
                next_reminder = now + self.reminder_s

    def _update(self) -> bool:
        """Look at the session's links again; whether an endpoint was reached or lost (each logged)."""
        links = [d for link in self.session.info.links() if (d := _parse_locator(link.dst)) is not None]
        now = {e: any(self._matches(e, want, d) for d in links) for e, want in self._parsed.items()}
        with self._lock:
            before, self._reached = self._reached, now
            if all(before.values()) and not all(now.values()):
                self._since = time.monotonic()  # a new wait begins
        for endpoint, reached in now.items():
            if reached and not before[endpoint]:
                self.log.info("%s: reached the peer at %s", self.name, endpoint)
            elif before[endpoint] and not reached:
                why = f" ({self.tls.status()})" if self.tls is not None and not self.tls.usable() else ""
                self.log.info("%s: lost the peer at %s; waiting for it%s", self.name, endpoint, why)
        return now != before

    def _matches(self, endpoint: str, want: Endpoint, got: Endpoint) -> bool:
        """Whether a link to ``got`` is one to ``want``: a host name matches the addresses it resolves to."""
        if want.protocol != got.protocol or want.port != got.port:
            return False
        if want.host == got.host:
            return True
        if endpoint not in self._addresses:
            try:
                infos = socket.getaddrinfo(want.host, want.port)
            except OSError:
                return False  # not resolvable (yet): asked again at the next link event
            self._addresses[endpoint] = {str(info[4][0]) for info in infos}
        return got.host in self._addresses[endpoint]


def _parse_locator(locator: str) -> Endpoint | None:
    try:
        return parse_endpoint(locator)
    except ValueError:
        return None  # a link of a kind we do not connect with (serial, a multicast group)
