"""Zenoh sessions with explicit endpoints and scouting off, and the QoS of each kind of key (design §2)."""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import zenoh

from teleview.common.config import ConfigError

PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
#: How long a client waits for its router at start before it gives up (and says why).
ROUTER_WAIT_S = 30.0
#: How often a client waiting for its router says so.
REMINDER_S = 3.0
#: Where in the Rust source a Zenoh error was raised: noise to whoever reads the message.
_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?")


class EndpointError(ConfigError):
    """A Zenoh endpoint that cannot be used (unparsable, or Zenoh refuses it); the message names it."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``PROTOCOL/HOST:PORT`` (``unixsock-stream/PATH``: ``host`` is the path, ``port`` 0)."""

    protocol: str
    host: str
    port: int


def parse_endpoint(endpoint: str, *, role: str = "endpoint", port_zero: bool = True) -> Endpoint:
    """``endpoint`` parsed, or :class:`EndpointError` naming it and what is wrong (``role``: "listen",
    "connect"). Zenoh's ``?metadata`` and ``#config`` suffixes are allowed and ignored here."""

    def bad(why: str) -> EndpointError:
        return EndpointError(f"{role} endpoint {endpoint!r}: {why} (expected e.g. tcp/127.0.0.1:7447)")

    locator = endpoint.partition("#")[0].partition("?")[0]
    protocol, slash, address = locator.partition("/")
    if not slash or protocol not in PROTOCOLS:
        raise bad(f"the protocol must be one of {', '.join(PROTOCOLS)}")
    if protocol == "unixsock-stream":
        if not address:
            raise bad("no socket path")
        return Endpoint(protocol, address, 0)
    host, colon, port = address.rpartition(":")
    if not colon or not host:
        raise bad("no HOST:PORT")
    if host.startswith("[") != host.endswith("]"):
        raise bad(f"unbalanced brackets in host {host!r}")
    if not port.isdigit() or not (0 if port_zero else 1) <= int(port) <= 65535:
        raise bad(f"port {port!r} is not a number within {0 if port_zero else 1}..65535")
    return Endpoint(protocol, host.removeprefix("[").removesuffix("]"), int(port))


def check_endpoint(endpoint: str, *, role: str = "endpoint") -> str:
    """``endpoint`` itself if it parses (a listen port may be 0: any free port; a connect port may not)."""
    parse_endpoint(endpoint, role=role, port_zero=role != "connect")
    return endpoint


def base_config(path: str | None, *, flag: str = "--zenoh-config") -> zenoh.Config:
    """Zenoh's defaults, or the JSON5 file ``path`` (given as ``flag``); :class:`ConfigError` naming it."""
    if path is None:
        return zenoh.Config()
    try:
        return zenoh.Config.from_file(path)
    except (zenoh.ZError, OSError) as exc:  # a missing file, bad JSON5 or a key Zenoh does not know
        reason = " ".join(_RUST_LOCATION.sub("", str(exc)).split())  # one line: JSON5's is a drawing
        raise ConfigError(f"{flag} {path}: {reason}") from None


def session_config(
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    mode: str = "peer",
    zenoh_config: str | None = None,
) -> zenoh.Config:
    """A configuration that talks only to the given endpoints: multicast and gossip scouting off.

    ``zenoh_config`` (a Zenoh JSON5 file: TLS, access, tuning) lies under our settings: what we set
    below wins, the endpoints and mode given here win when given, and the rest of the file stays."""
    cfg = base_config(zenoh_config)
    defaults = zenoh.Config()
    if zenoh_config is None or cfg.get_json("mode") == defaults.get_json("mode"):
        cfg.insert_json5("mode", json.dumps(mode))
    for role, endpoints in (("connect", connect), ("listen", listen)):
        key = f"{role}/endpoints"
        if endpoints or zenoh_config is None or cfg.get_json(key) == defaults.get_json(key):
            cfg.insert_json5(key, json.dumps([check_endpoint(e, role=role) for e in endpoints]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    # A 3008x1504 JPEG is ~600 KB, ten 64 KB batches: with the defaults (2 batches queued per priority,
    # 50 ms to queue all fragments) a busy sender drops whole frames. Queue more, wait longer, still drop
    # rather than block when the link really is too slow (design §2: frames DROP).
    cfg.insert_json5("transport/link/tx/queue/size/data", "16")
    cfg.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop", "5000")
    cfg.insert_json5(
        "transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments", "250000"
    )
    # Zenoh moves large payloads between processes of one host through shared memory, sending only a
    # reference over the link: on loopback, frames would go round a latency proxy's bandwidth limit. The
    # drone and the ground are different hosts; nothing of ours gains from it.
    cfg.insert_json5("transport/shared_memory/enabled", "false")
    # A link that drops (a radio outage) comes back on its own: keep trying the connect endpoints, at
    # most a quarter second apart, for ever, and start even when the other side is not up yet. The video
    # is to be back within a second of the radio: the wait for the next attempt, the handshake over the
    # radio and a keyframe all fit in it (half a second apart, a loaded host took 1.2 s).
    cfg.insert_json5("connect/timeout_ms", "-1")
    cfg.insert_json5("connect/exit_on_failure", "false")
    cfg.insert_json5(
        "connect/retry",
        json.dumps({"period_init_ms": 100, "period_max_ms": 250, "period_increase_factor": 1.5}),
    )
    return cfg


def open_session(
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    zenoh_config: str | None = None,
    mode: str = "peer",
    router_wait_s: float = ROUTER_WAIT_S,
    log: logging.Logger | None = None,
) -> zenoh.Session:
    """A session on these endpoints, or :class:`EndpointError` naming the one Zenoh refused (a port in
    use, an address not of this host, a host name that does not resolve).

    A client (the mode given, or its ``zenoh_config``'s) has no session without a router: it waits for
    one up to ``router_wait_s`` (or the file's ``connect/timeout_ms``), saying on ``log`` every few
    seconds what it waits for and what it can tell about why (:mod:`teleview.common.tls_check`), then
    gives up with an :class:`EndpointError` that says the same (a service exits; systemd restarts it)."""
    config = session_config(connect=connect, listen=listen, zenoh_config=zenoh_config, mode=mode)
    if json.loads(config.get_json("mode")) == "client":
        return _open_client(config, _file_wait_s(zenoh_config) or router_wait_s, log)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise _refused(exc, connect, listen) from None


def _file_wait_s(zenoh_config: str | None) -> float | None:
    """The wait a Zenoh file sets for a client (``connect/timeout_ms``, a number or ``{client: N}``)."""
    if zenoh_config is None:
        return None
    value = json.loads(base_config(zenoh_config).get_json("connect/timeout_ms"))
    if isinstance(value, dict):
        value = value.get("client")
    return value / 1000 if isinstance(value, int | float) and value > 0 else None


def _open_client(config: zenoh.Config, wait_s: float, log: logging.Logger | None) -> zenoh.Session:
    from teleview.common.tls_check import identity, no_router_reason  # noqa: PLC0415 - TLS users only

    endpoints = list(json.loads(config.get_json("connect/endpoints")))
    reason = no_router_reason(identity(config), endpoints)
    config.insert_json5("connect/timeout_ms", str(round(wait_s * 1000)))
    done = threading.Event()

    def remind() -> None:
        started = time.monotonic()
        while not done.wait(REMINDER_S):
            if log is not None:
                log.warning(
                    "waiting for a router (%.0f of %.0f s): %s", time.monotonic() - started, wait_s, reason
                )

    threading.Thread(target=remind, name="router-wait", daemon=True).start()
    try:
        return zenoh.open(config)
    except zenoh.ZError:
        raise EndpointError(f"Zenoh session: {reason} (waited {wait_s:.0f} s)") from None
    finally:
        done.set()


def _refused(exc: zenoh.ZError, connect: Sequence[str], listen: Sequence[str]) -> EndpointError:
    reason = _RUST_LOCATION.sub("", str(exc)).strip()
    if not any(endpoint in reason for endpoint in [*listen, *connect]):
        where = "; ".join(
            f"{role} {', '.join(endpoints)}"
            for role, endpoints in (("listen", listen), ("connect", connect))
            if endpoints
        )
        reason = f"{reason} ({where or 'no endpoints'})"
    return EndpointError(f"Zenoh session: {reason}")


@dataclass(frozen=True)
class Qos:
    priority: zenoh.Priority
    congestion_control: zenoh.CongestionControl
    express: bool


#: Frames: dropped rather than queued when the link is congested; the subscriber keeps the latest.
FRAMES = Qos(zenoh.Priority.DATA, zenoh.CongestionControl.DROP, False)
#: Attitude: highest data priority, sent at once.
ATTITUDE = Qos(zenoh.Priority.REAL_TIME, zenoh.CongestionControl.DROP, True)
#: Commands: never dropped, sent at once.
COMMANDS = Qos(zenoh.Priority.INTERACTIVE_HIGH, zenoh.CongestionControl.BLOCK, True)
#: Health and other housekeeping.
HOUSEKEEPING = Qos(zenoh.Priority.DATA_LOW, zenoh.CongestionControl.DROP, False)


def publisher(session: zenoh.Session, key: str, qos: Qos) -> zenoh.Publisher:
    return session.declare_publisher(
        key, priority=qos.priority, congestion_control=qos.congestion_control, express=qos.express
    )


def close_session(session: zenoh.Session | None, declared: list[Any]) -> None:
    """Undeclare what a service declared (subscribers, queryables, tokens), then close its session."""
    for entity in declared:
        entity.undeclare()
    declared.clear()
    if session is not None:
        session.close()
