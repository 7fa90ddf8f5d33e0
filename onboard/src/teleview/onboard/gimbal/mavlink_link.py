"""A MAVLink 2 endpoint over UDP with optional signing, shared by the gimbal driver and the simulated device.

Every datagram is parsed on its own; messages that fail the CRC, carry no signature or a wrong one while
signing is on, or cannot be decoded are dropped and counted by reason, never raised.
"""

from __future__ import annotations

import hashlib
import select
import socket
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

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


def nan() -> float:
    return float("nan")
