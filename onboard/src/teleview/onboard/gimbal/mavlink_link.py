"""A MAVLink 2 endpoint over UDP with optional signing, shared by the gimbal driver and the simulated device.

Every datagram is parsed on its own; messages that fail the CRC, carry no signature or a wrong one while
signing is on, or cannot be decoded are dropped and counted by reason, never raised.
"""

from __future__ import annotations

import hashlib
import logging
import select
import socket
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from teleview.common.devices import parse_udp_endpoint

MAVLINK2_MAGIC = 0xFD
SIGNED_FLAG = 0x01
#: MAVLink signing timestamps count 10 µs units since 2015-01-01.
SIGNING_EPOCH_S = 1420070400


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path``: 64 hex digits, or a passphrase hashed with SHA-256 (as MAVProxy does)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise ValueError(f"cannot read MAVLink signing key file {p}: {exc.strerror or exc}") from exc
    if not text:
        raise ValueError(f"MAVLink signing key file {p} is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()


def _reason(message: Any, datagram: bytes) -> str:
    text = str(getattr(message, "reason", "")).lower()
    if "signature" in text:
        signed = len(datagram) > 2 and datagram[0] == MAVLINK2_MAGIC and datagram[2] & SIGNED_FLAG
        return "bad_signature" if signed else "unsigned"
    if "crc" in text:
        return "bad_crc"
    return "malformed"


class MavlinkLink:
    """One UDP socket speaking MAVLink 2. ``peer`` is where :meth:`send` goes (None: the last sender)."""

    def __init__(
        self,
        *,
        bind: tuple[str, int],
        peer: tuple[str, int] | None,
        system_id: int,
        component_id: int,
        key: bytes | None = None,
        link_id: int = 0,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise OSError(f"cannot bind UDP {bind[0]}:{bind[1]}: {exc.strerror or exc}") from exc
        self.sock.setblocking(False)
        self.peer = peer
        self.learn_peer = peer is None
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.signing = key is not None
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.send_errors = 0
        self.last_rx_monotonic: float | None = None

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def send(self, message: Any) -> bool:
        """Pack (and sign) ``message`` and send it to the peer; False when there is none or it failed."""
        if self.peer is None:
            return False
        try:
            self.sock.sendto(message.pack(self.mav), self.peer)
        except OSError:
            self.send_errors += 1
            return False
        return True

    def poll(self, timeout: float) -> list[tuple[Any, tuple[str, int]]]:
        """Messages that arrive within ``timeout`` seconds (all datagrams waiting once one has come)."""
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        out: list[tuple[Any, tuple[str, int]]] = []
        if not ready:
            return out
        while True:
            try:
                datagram, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                return out
            except OSError:  # e.g. ICMP port unreachable from an earlier send
                self.send_errors += 1
                return out
            accepted = False
            for message in self.mav.parse_buffer(datagram) or []:
                kind = message.get_type()
                if kind == "BAD_DATA":
                    self.rejected[_reason(message, datagram)] += 1
                    continue
                accepted = True
                self.received[kind] += 1
                out.append((message, (str(addr[0]), int(addr[1]))))
            if accepted:
                self.last_rx_monotonic = time.monotonic()
                if self.learn_peer:
                    self.peer = (str(addr[0]), int(addr[1]))

    def close(self) -> None:
        self.sock.close()


class BootClock:
    """Maps a device's millisecond boot clock onto this host's ns clock with a minimum-offset filter."""

    def __init__(self, window: int = 500) -> None:
        self._offsets: deque[int] = deque(maxlen=window)
        self._last = 0

    def stamp(self, boot_ms: int, arrival_ns: int) -> int:
        self._offsets.append(arrival_ns - boot_ms * 1_000_000)
        stamp = boot_ms * 1_000_000 + min(self._offsets)
        self._last = max(stamp, self._last + 1)
        return self._last


class PeerConfig(Protocol):
    """What a MAVLink driver's config says of its link (``MavlinkGimbal``, ``MavlinkAutopilot``)."""

    @property
    def endpoint(self) -> str: ...
    @property
    def bind(self) -> str: ...
    @property
    def system_id(self) -> int: ...
    @property
    def component_id(self) -> int: ...
    @property
    def signing_key_file(self) -> str | None: ...
    @property
    def heartbeat_s(self) -> float: ...
    @property
    def link_timeout_s(self) -> float: ...


class MavlinkPeer:
    """A driver's MAVLink 2 link to one device, on a thread of its own: heartbeats of ``mav_type`` to
    the configured endpoint, every message received handed to ``handle`` (with its arrival, this host's
    ns clock), and the link's state (down, up, lost) logged as ``{name} link ...`` when it changes."""

    def __init__(
        self,
        config: PeerConfig,
        *,
        name: str,
        mav_type: int,
        handle: Callable[[Any, int], None],
        log: logging.Logger,
        link_id: int = 0,
    ) -> None:
        self.config, self.name, self.mav_type, self.handle, self.log = config, name, mav_type, handle, log
        self.link_id = link_id
        self.link: MavlinkLink | None = None
        self.state = "down"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Open the link and start its thread; ValueError or OSError (naming why) if it cannot open."""
        c = self.config
        key = load_signing_key(c.signing_key_file) if c.signing_key_file else None
        self.link = MavlinkLink(
            bind=parse_udp_endpoint(c.bind),
            peer=parse_udp_endpoint(c.endpoint),
            system_id=c.system_id,
            component_id=c.component_id,
            key=key,
            link_id=self.link_id,
        )
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"mavlink-{self.name}", daemon=True)
        self._thread.start()
        signed = " (signed)" if key else ""
        self.log.info("%s: MAVLink 2 to %s from %s%s", self.name, c.endpoint, self.link.address, signed)

    def _run(self) -> None:
        link = self.link
        assert link is not None
        next_heartbeat = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_heartbeat:
                link.send(link.mav.heartbeat_encode(self.mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
                next_heartbeat = now + self.config.heartbeat_s
            for message, _ in link.poll(min(0.05, max(0.0, next_heartbeat - time.monotonic()))):
                self.handle(message, time.time_ns())
            last = link.last_rx_monotonic
            up = last is not None and time.monotonic() - last <= self.config.link_timeout_s
            state = "up" if up else ("lost" if last is not None else "down")
            if state != self.state:
                self.log.info("%s link %s (%s)", self.name, state, self.config.endpoint)
                self.state = state

    def close(self) -> None:
        """Stop the thread and close the link; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self.link is not None:
            self.link.close()
            self.link = None

    def health(self) -> dict[str, float | int | str]:
        """The link's state and counters."""
        link = self.link
        out: dict[str, float | int | str] = {
            "driver": "mavlink",
            "state": self.state,
            "endpoint": self.config.endpoint,
        }
        if link is None:
            return out
        last = link.last_rx_monotonic
        out["last_rx_age_s"] = -1.0 if last is None else round(time.monotonic() - last, 3)
        out["signed"] = int(link.signing)
        out["send_errors"] = link.send_errors
        out.update({f"rx_{k.lower()}": v for k, v in link.received.items()})
        out.update({f"rejected_{k}": v for k, v in link.rejected.items()})
        return out


def nan() -> float:
    return float("nan")
