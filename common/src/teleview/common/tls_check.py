"""What a service can tell about its own TLS identity, for the log and health when it has no router.

Zenoh does not say why a TLS session was refused (a Rust warning at most), so a client that never gets a
session looks like one whose router is down. The certificate a session presents is named in its own
configuration (``transport/link/tls``); :func:`describe` checks it the way the router will: present,
readable, within its validity, signed by the deployment's CA. What it cannot see (the router's CA being
another, the router's access control) is named as the remaining possibility by :func:`no_router_reason`.
"""

from __future__ import annotations

import datetime
import json
from dataclasses import dataclass
from pathlib import Path

import zenoh
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.x509.oid import NameOID


@dataclass(frozen=True)
class Identity:
    """The certificate a session presents: its common name and validity, or why there is none usable."""

    common_name: str = ""
    not_after: datetime.datetime | None = None
    problem: str = ""  # set when the file is missing, unreadable or not of the CA

    def status(self, now: datetime.datetime | None = None) -> str:
        """One line: ``drone1 valid until 2027-12-20 09:00 UTC``, or what is wrong with it."""
        if self.problem:
            return self.problem
        if self.not_after is None:
            return "no client certificate"
        when = self.not_after.strftime("%Y-%m-%d %H:%M:%S UTC")
        if (now or datetime.datetime.now(datetime.UTC)) >= self.not_after:
            return f"certificate {self.common_name} expired at {when}"
        return f"{self.common_name} valid until {when}"

    def usable(self, now: datetime.datetime | None = None) -> bool:
        return (
            not self.problem
            and self.not_after is not None
            and (now or datetime.datetime.now(datetime.UTC)) < self.not_after
        )


def tls_settings(config: zenoh.Config) -> dict[str, object]:
    """The ``transport/link/tls`` section of a Zenoh configuration (empty when it has none)."""
    try:
        value = json.loads(config.get_json("transport/link/tls"))
    except (zenoh.ZError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def identity(config: zenoh.Config) -> Identity | None:
    """The client certificate ``config`` presents on TLS links, checked; None when it sets none and does
    not ask for mutual TLS (plain TCP, or TLS without client authentication)."""
    tls = tls_settings(config)
    cert_path, ca_path = tls.get("connect_certificate"), tls.get("root_ca_certificate")
    if not cert_path:
        return (
            Identity(problem="no client certificate (transport/link/tls/connect_certificate)")
            if tls.get("enable_mtls")
            else None
        )
    try:
        cert = x509.load_pem_x509_certificate(Path(str(cert_path)).read_bytes())
    except (OSError, ValueError) as exc:
        return Identity(problem=f"client certificate {cert_path}: {getattr(exc, 'strerror', None) or exc}")
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    name = str(names[0].value) if names else "(no common name)"
    if ca_path:
        try:
            ca = x509.load_pem_x509_certificate(Path(str(ca_path)).read_bytes())
            cert.verify_directly_issued_by(ca)
        except (OSError, ValueError, TypeError, InvalidSignature) as exc:
            why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            return Identity(
                name, cert.not_valid_after_utc, f"certificate {name} is not of the CA {ca_path}: {why}"
            )
    return Identity(name, cert.not_valid_after_utc)


def no_router_reason(ident: Identity | None, endpoints: list[str]) -> str:
    """Why a client may have no router, as far as it can tell from here."""
    where = ", ".join(endpoints) or "its connect endpoints"
    if ident is not None and not ident.usable():
        return f"no router at {where}: {ident.status()}"
    if ident is not None:
        return (
            f"no router at {where}: none answers, or it refused {ident.common_name}'s certificate "
            "(a router of another CA) or its access"
        )
    return f"no router at {where}: none answers"
