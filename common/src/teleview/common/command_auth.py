"""Who sent a command: defence in depth behind the router's access control, which applies at the router
only (a misconfigured router, or a peer on the drone's own network, reaches the services directly).

A sender with a certificate of the deployment's CA (its Zenoh TLS identity, ``connect_certificate`` and
``connect_private_key``) signs each command: ECDSA over the key expression, a stamp and the payload, sent
in the attachment with its certificate (:class:`~teleview.common.messages.CommandSignature`). A receiver
configured with the senders it expects (``command_senders``: common names) takes a command only when it
is signed, its certificate is of the CA and names an expected sender, the signature holds, and its stamp
is newer than the last one taken from that sender (a recorded command played again is refused). Each
refusal is counted by reason and logged with the sender it claimed.

A receiver that has a boot id (a random one per start, which its clock queryable answers with) also
takes a command only when it was signed for that boot and its stamp, the sender's time mapped to the
receiver's clock (:class:`~teleview.common.clock.RemoteClock`), is within ``window_s`` of now: a
command recorded before a restart, or held back and played later, is refused, though the memory of the
last stamps went with the restart.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from teleview.common import messages
from teleview.common.certs import load_key_pair
from teleview.common.clock import RemoteClock
from teleview.common.config import ConfigError
from teleview.common.tls_check import tls_settings


class CommandRefused(ValueError):
    """A command whose sender is not one expected; ``reason`` is its counter's name."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def _signed_bytes(key: str, stamp_ns: int, boot_id: str, payload: bytes) -> bytes:
    return b"\0".join(
        (b"teleview-command-2", key.encode(), str(stamp_ns).encode(), boot_id.encode(), payload)
    )


class CommandSigner:
    """Signs commands with a host's key; its certificate goes with each."""

    def __init__(self, certificate: Path, key: Path) -> None:
        try:
            cert, private = load_key_pair(certificate, key)
        except ValueError as exc:
            raise ConfigError(f"command signing: {certificate}, {key}: {exc}") from None
        self._cert = cert.public_bytes(serialization.Encoding.DER)
        self._key = private
        self._last = 0
        self._lock = threading.Lock()

    def attachment(self, key: str, payload: bytes, *, receiver: RemoteClock | None = None) -> bytes:
        """The signature of a command for ``receiver`` (its clock and boot; None: this host's clock and no
        boot, which a receiver with a boot id refuses)."""
        now = receiver.now_ns() if receiver is not None else time.time_ns()
        boot = receiver.boot_id if receiver is not None else ""
        with self._lock:  # stamps strictly increase, even within one clock tick
            self._last = stamp = max(now, self._last + 1)
        signature = self._key.sign(_signed_bytes(key, stamp, boot, payload), ec.ECDSA(hashes.SHA256()))
        return messages.encode(
            messages.CommandSignature(
                certificate=self._cert, stamp_ns=stamp, signature=signature, boot_id=boot
            )
        )


class CommandVerifier:
    """Takes commands only from ``senders`` (certificate common names) of the CA in ``ca``."""

    def __init__(
        self, ca: Path, senders: frozenset[str], *, boot_id: str | None = None, window_s: float = 1.0
    ) -> None:
        self.boot_id, self.window_ns = boot_id, int(window_s * 1e9)
        try:
            self._ca = x509.load_pem_x509_certificate(ca.read_bytes())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"command_ca {ca}: {getattr(exc, 'strerror', None) or exc}") from None
        self.senders = senders
        self._known: dict[bytes, tuple[str, ec.EllipticCurvePublicKey]] = {}  # DER -> verified CN, key
        self._last: dict[str, int] = {}
        self._lock = threading.Lock()

    def _sender(self, der: bytes) -> tuple[str, ec.EllipticCurvePublicKey]:
        known = self._known.get(der)
        if known is not None:
            return known
        try:
            cert = x509.load_der_x509_certificate(der)
            cert.verify_directly_issued_by(self._ca)
        except (ValueError, TypeError, InvalidSignature) as exc:
            raise CommandRefused(
                "unknown_sender", f"a certificate not of the deployment's CA ({exc or 'signature'})"
            ) from None
        now = time.time()
        if not cert.not_valid_before_utc.timestamp() <= now < cert.not_valid_after_utc.timestamp():
            raise CommandRefused("unknown_sender", "a certificate outside its validity")
        names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
        public = cert.public_key()
        if not names or not isinstance(public, ec.EllipticCurvePublicKey):
            raise CommandRefused("unknown_sender", "a certificate with no common name or no EC key")
        known = (str(names[0].value), public)
        if len(self._known) < 256:  # a flood of certificates is verified each time rather than kept
            self._known[der] = known
        return known

    def check(self, key: str, payload: bytes, attachment: bytes | None) -> str:
        """The sender's common name, or :class:`CommandRefused` (unsigned, unknown_sender,
        unexpected_sender, bad_signature, replayed)."""
        if attachment is None:
            raise CommandRefused("unsigned", "no signature")
        try:
            signed = messages.decode(attachment, messages.CommandSignature)
        except messages.MessageError as exc:
            raise CommandRefused(
                "unsigned", f"an attachment that is not a signature ({exc.reason})"
            ) from None
        name, public = self._sender(signed.certificate)
        if name not in self.senders:
            raise CommandRefused(
                "unexpected_sender", f"{name} is not among {', '.join(sorted(self.senders))}"
            )
        try:
            public.verify(
                signed.signature,
                _signed_bytes(key, signed.stamp_ns, signed.boot_id, payload),
                ec.ECDSA(hashes.SHA256()),
            )
        except InvalidSignature:
            raise CommandRefused("bad_signature", f"{name}'s signature does not match the command") from None
        self._check_fresh(name, signed)
        with self._lock:
            if signed.stamp_ns <= self._last.get(name, 0):
                raise CommandRefused(
                    "replayed", f"{name}'s stamp {signed.stamp_ns} is not newer than the last"
                )
            self._last[name] = signed.stamp_ns
        return name

    def _check_fresh(self, name: str, signed: messages.CommandSignature) -> None:
        """For a receiver with a boot id: signed for this boot, and stamped within the window of now."""
        if self.boot_id is None:
            return
        if signed.boot_id != self.boot_id:
            raise CommandRefused(
                "other_boot",
                f"{name}'s command is for boot {signed.boot_id or '(none)'}, this is {self.boot_id}",
            )
        age = time.time_ns() - signed.stamp_ns
        if age > self.window_ns:
            raise CommandRefused("stale", f"{name}'s command is {age / 1e9:.2f} s old")
        if age < -self.window_ns:
            raise CommandRefused("future", f"{name}'s command is stamped {-age / 1e9:.2f} s ahead")


class RefusalLog:
    """Logs refused commands without flooding the log: the first of each reason at once, then at most one
    line per ``period_s`` with how many came meanwhile."""

    def __init__(self, log: logging.Logger, what: str, period_s: float = 5.0) -> None:
        self.log, self.what, self.period_s = log, what, period_s
        self._last: dict[str, float] = {}
        self._since: dict[str, int] = {}
        self._lock = threading.Lock()

    def note(self, refused: CommandRefused) -> None:
        now = time.monotonic()
        with self._lock:
            self._since[refused.reason] = self._since.get(refused.reason, 0) + 1
            if now - self._last.get(refused.reason, -1e9) < self.period_s:
                return
            self._last[refused.reason], count = now, self._since.pop(refused.reason)
        more = f" ({count} refused for this reason since the last line)" if count > 1 else ""
        self.log.warning("%s refused: %s%s", self.what, refused, more)


def _tls(zenoh_config: str | None) -> dict[str, str]:
    if zenoh_config is None:
        return {}
    from teleview.common.session import base_config  # noqa: PLC0415 - a cycle: session imports little

    return {k: v for k, v in tls_settings(base_config(zenoh_config)).items() if isinstance(v, str)}


def signer_for(zenoh_config: str | None) -> CommandSigner | None:
    """A signer with the host's Zenoh TLS identity (``connect_certificate``, ``connect_private_key`` of its
    ``--zenoh-config``), or None where it has none (the loopback demo: commands go unsigned)."""
    tls = _tls(zenoh_config)
    cert, key = tls.get("connect_certificate"), tls.get("connect_private_key")
    return CommandSigner(Path(cert), Path(key)) if cert and key else None


def verifier_for(
    senders: Sequence[str],
    ca: str | None,
    zenoh_config: str | None,
    *,
    field: str,
    boot_id: str | None = None,
    window_s: float = 1.0,
    refuse_without_senders: bool = False,
) -> CommandVerifier | None:
    """A verifier for ``senders`` (none: every command is taken, as on the loopback demo), with ``ca`` or
    else the ``root_ca_certificate`` of the service's ``--zenoh-config``; ``field`` names the setting.
    ``refuse_without_senders``: in a deployment (a CA to check by) no senders means no command is
    taken, and the log says so, rather than anyone's."""
    if not senders:
        root = ca or _tls(zenoh_config).get("root_ca_certificate")
        if not refuse_without_senders or not root:
            return None
        logging.getLogger("teleview.command_auth").warning(
            "%s.command_senders is empty in a deployment: every command is refused (name the hosts that may "
            "send them)",
            field,
        )
        return CommandVerifier(Path(root), frozenset(), boot_id=boot_id, window_s=window_s)
    root = ca or _tls(zenoh_config).get("root_ca_certificate")
    if not root:
        raise ConfigError(
            f"{field}.command_senders is set but there is no CA to check them by: give {field}.command_ca or "
            "a --zenoh-config with transport/link/tls/root_ca_certificate"
        )
    return CommandVerifier(Path(root), frozenset(senders), boot_id=boot_id, window_s=window_s)
