"""The shape every long-running teleview service shares: a Zenoh session on its endpoints, the entities it
declared, its threads, a liveliness token and a health publisher on ``teleview/{id}/health/{role}``, the
"up" and "stopped" log lines, and an orderly close (threads first, then what was declared, then the
session). A service subclasses :class:`ServiceBase`, declares in its ``start`` after :meth:`open`, and
calls :meth:`close_base` at the end of its ``close``."""

from __future__ import annotations

import functools
import json
import logging
import secrets
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from teleview.common import keys, messages, sd_notify
from teleview.common.clock import RemoteClock
from teleview.common.memory import MemoryReturner
from teleview.common.peers import PeerWatch
from teleview.common.session import HOUSEKEEPING, close_session, open_session, publisher, session_config
from teleview.common.tls_check import identity


class ServiceBase:
    """``role``: the service's name in its health key (``onboard``, ``ground``); ``entity``: the vehicle
    or cell it serves; ``zenoh_config``: a Zenoh JSON5 file under our settings (``--zenoh-config``);
    ``label``: its name in the log lines (default: the role)."""

    def __init__(
        self,
        role: str,
        entity: str,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
        label: str | None = None,
    ) -> None:
        self.role, self.entity, self.label = keys.check_id(role), keys.check_id(entity), label or role
        self._connect, self._listen = list(connect), list(listen)
        self._zenoh_config = zenoh_config
        self._log = logging.getLogger(f"teleview.{role.split('-', maxsplit=1)[0]}")
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self.session: zenoh.Session | None = None
        self.peers: PeerWatch | None = None
        self._pub_health: zenoh.Publisher | None = None
        self._up = False
        #: This start of the service: random, so no two share one; a command signed for another is refused.
        self.boot_id = secrets.token_hex(8)
        self.clock_errors: Counter[str] = Counter()

    def open(self) -> zenoh.Session:
        """The session, the watch on the ``--connect`` peers, the liveliness token and health publisher."""
        self.session = session = open_session(
            connect=self._connect, listen=self._listen, zenoh_config=self._zenoh_config, log=self._log
        )
        config = session_config(connect=self._connect, listen=self._listen, zenoh_config=self._zenoh_config)
        client = json.loads(config.get_json("mode")) == "client"
        connect = list(json.loads(config.get_json("connect/endpoints")))
        health = keys.health(self.entity, self.role)
        self._pub_health = publisher(session, health, HOUSEKEEPING)
        self._declared.append(session.liveliness().declare_token(health))
        self.peers = PeerWatch(
            session,
            connect,
            name=f"{self.label} {self.entity}",
            log=self._log,
            tls=identity(config),
            client=client,
        )
        self.peers.start()
        return session

    def declare(self, *entities: Any) -> None:
        """Subscribers, queryables and tokens undeclared at close, in order."""
        self._declared.extend(entities)

    def spawn(self, target: Callable[[], None], name: str) -> threading.Thread:
        """A thread of the service's, joined at close (``target`` ends when :attr:`stopping` is set)."""
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)
        return thread

    @property
    def stopping(self) -> threading.Event:
        return self._stop

    def follow_clocks(self, entities: Sequence[str]) -> dict[str, RemoteClock]:
        """Each entity's clock and boot (its ``clock`` queryable), kept up on a thread of the service's:
        what a sender of signed commands stamps them for (:mod:`teleview.common.command_auth`); failed
        exchanges are counted in :attr:`clock_errors`."""
        assert self.session is not None, "open() first"
        clocks = {e: RemoteClock(keys.clock(e)) for e in entities}
        for entity, clock in clocks.items():
            session = self.session
            self.spawn(
                functools.partial(clock.loop, session, self._stop, self.clock_errors), f"clock-{entity}"
            )
        return clocks

    def publish_health(self, health: bytes) -> None:
        if self._pub_health is not None:
            self._pub_health.put(health)

    def start_health(self, period_s: float, counters: Callable[[], dict[str, float | int | str]]) -> None:
        """Publish :class:`~teleview.common.messages.Health` every ``period_s`` from a thread of its own:
        ``counters()`` as its ``commands`` section, with the ``--connect`` peers' state."""

        def tick(_n: int) -> None:
            health = messages.Health(
                service=self.role,
                stamp_ns=time.time_ns(),
                boot_id=self.boot_id,
                commands=counters(),
                peers=self.peers.health() if self.peers is not None else {},
            )
            self.publish_health(messages.encode(health))

        self.spawn(functools.partial(self.health_loop, period_s, tick), f"{self.role}-health")

    def health_loop(self, period_s: float, tick: Callable[[int], None]) -> None:
        """Calls ``tick(n)`` every ``period_s`` until the service stops, returning what a burst of frames
        left in the allocator (after an outage) between ticks; ``tick`` publishes what it will."""
        memory, n = MemoryReturner(), 0
        while not self._stop.wait(period_s):
            n += 1
            memory.release()
            tick(n)
            sd_notify.notify("WATCHDOG=1")  # the beat systemd's watchdog listens for

    def announce_up(self, detail: str = "") -> None:
        self._up = True
        sd_notify.notify("READY=1")
        self._log.info(
            "%s %s: up (listen %s, connect %s%s)",
            self.label,
            self.entity,
            self._listen or "-",
            self._connect or "-",
            f", {detail}" if detail else "",
        )

    def request_stop(self) -> None:
        self._stop.set()

    def join_threads(self, join_s: float = 3.0) -> None:
        """Stop and join the service's threads (a service that must do more before its entities go, such
        as draining a delay line into a publisher, calls this first)."""
        self._stop.set()
        for thread in self._threads:
            thread.join(join_s)
        self._threads.clear()

    def close_base(self, join_s: float = 3.0, detail: str = "") -> None:
        """Threads first (asked to stop), then what was declared, then the session; says so if it was up."""
        sd_notify.notify("STOPPING=1")
        self.join_threads(join_s)
        if self.peers is not None:
            self.peers.close()
        close_session(self.session, self._declared)
        self.session = None
        if self._up:  # a start that failed says why instead
            self._log.info("%s %s: stopped%s", self.label, self.entity, f" ({detail})" if detail else "")
