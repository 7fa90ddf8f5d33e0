"""Certificates for a deployment's mutual TLS (``teleview deploy certs``): a certificate authority and, per
host, a key and a certificate with the host's name as its common name (what the router's access control
matches, ``cert_common_names``) and as a subject alternative name (what a client checks the server by).

Made with the ``cryptography`` library, ECDSA P-256 keys (rustls, Zenoh's TLS, takes them). The CA is
valid for :data:`CA_DAYS` and a host's certificate for a year, never past the CA's own expiry, so a fleet
does not expire on one day. The CA's key lives in a folder of its own (``--ca-dir``, default ``ca/``
under the hosts' folder, 0700), optionally encrypted with a passphrase, never beside a host's files. A
host's certificate may only sign (the TLS 1.3 handshake, signed commands) and authenticate a TLS client
or server. Keys are written 0600; every file is made exclusively (``O_EXCL``) as a temporary file,
synced, and renamed into place, and nothing is overwritten unless asked.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from teleview.common.config import UsageError

CA_NAME = "ca"
CA_DIR = "ca"
#: How long the authority is valid (days): ten years; a host's certificate (a year) is renewed under it.
CA_DAYS = 3650
HOST_DAYS = 365
_HOST = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,62}$")


@dataclass(frozen=True)
class Written:
    """What :func:`make_certs` wrote: the CA's certificate and key, then each host's."""

    ca_cert: Path
    ca_key: Path
    hosts: dict[str, tuple[Path, Path]]  # host -> (certificate, key)


def load_key_pair(
    cert_path: Path, key_path: Path, *, password: bytes | None = None
) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A PEM certificate and its EC private key as ``teleview deploy certs`` writes them; ValueError
    saying what is wrong (a file missing or unreadable, not PEM, not an EC key, a wrong passphrase)."""
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=password)
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"{getattr(exc, 'strerror', None) or exc}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{key_path} is not an EC key (teleview deploy certs makes them)")
    return cert, key


def _check_host(name: str) -> str:
    if name == CA_NAME or not _HOST.match(name):
        raise UsageError(
            f"--hosts: {name!r} is not a host name (letters, digits, '.', '_', '-'; not {CA_NAME!r})"
        )
    return name


def _alt_name(text: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(text))
    except ValueError:
        return x509.DNSName(text)


def _write(path: Path, data: bytes, *, secret: bool) -> None:
    """``data`` to ``path`` through a temporary file beside it, made exclusively (a name planted there,
    a symbolic link, is not followed), synced, and renamed into place; the folder synced after (0600 if
    ``secret``)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.unlink(missing_ok=True)  # left by a run that died between writing and renaming
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    folder = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


def _key_pem(key: ec.EllipticCurvePrivateKey, passphrase: bytes | None = None) -> bytes:
    encryption = (
        serialization.BestAvailableEncryption(passphrase) if passphrase else serialization.NoEncryption()
    )
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, encryption)


def _certificate(
    subject: str,
    key: ec.EllipticCurvePrivateKey,
    issuer: tuple[x509.Certificate, ec.EllipticCurvePrivateKey] | None,
    *,
    alt_names: Sequence[str],
    days: int,
    now: datetime.datetime,
) -> x509.Certificate:
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    builder = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(issuer[0].subject if issuer else name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(expiry(now, days, None if issuer is None else issuer[0]))
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )
    if issuer is None:  # the authority
        builder = builder.add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        usage = {"key_cert_sign": True, "crl_sign": True}
    else:
        builder = (
            builder.add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                critical=False,
            )
            .add_extension(x509.SubjectAlternativeName([_alt_name(n) for n in alt_names]), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer[1].public_key()), critical=False
            )
        )
        usage = {"digital_signature": True}  # TLS 1.3 (ECDHE) and signed commands only sign
    flags = (
        dict.fromkeys(
            (
                "digital_signature",
                "content_commitment",
                "key_encipherment",
                "data_encipherment",
                "key_agreement",
                "key_cert_sign",
                "crl_sign",
            ),
            False,
        )
        | usage
    )
    builder = builder.add_extension(
        x509.KeyUsage(**flags, encipher_only=False, decipher_only=False), critical=True
    )
    return builder.sign(issuer[1] if issuer else key, hashes.SHA256())


def expiry(now: datetime.datetime, days: int, ca: x509.Certificate | None) -> datetime.datetime:
    """``days`` from ``now``, but never past the authority's own expiry."""
    wanted = now + datetime.timedelta(days=days)
    return wanted if ca is None else min(wanted, ca.not_valid_after_utc)


def _check_request(
    out: Path, hosts: Sequence[str], alt_names: Mapping[str, Sequence[str]] | None, days: int, force: bool
) -> tuple[list[str], dict[str, Sequence[str]]]:
    """The hosts and their extra names, checked; :class:`UsageError` before anything is written."""
    names = [_check_host(h) for h in hosts]
    if not names:
        raise UsageError("--hosts: name at least one host")
    if len(set(names)) != len(names):
        raise UsageError(f"--hosts: a host named twice in {','.join(names)}")
    extra = dict(alt_names or {})
    unknown = sorted(set(extra) - set(names))
    if unknown:
        raise UsageError(f"--san: {', '.join(unknown)} is not among --hosts")
    if not 1 <= days <= 3650:
        raise UsageError(f"--days must be within 1..3650, got {days}")
    files = [out / f"{n}.{ext}" for n in names for ext in ("pem", "key")]
    existing = [str(f) for f in files if f.exists()]
    if existing and not force:
        raise UsageError(f"{', '.join(existing)} exist: give --force to replace them")
    return names, extra


def _issue(
    out: Path,
    names: Sequence[str],
    extra: Mapping[str, Sequence[str]],
    ca: tuple[x509.Certificate, ec.EllipticCurvePrivateKey],
    *,
    days: int,
    when: datetime.datetime,
    written: Written,
) -> Written:
    for host in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = _certificate(host, key, ca, alt_names=[host, *extra.get(host, ())], days=days, now=when)
        paths = (out / f"{host}.pem", out / f"{host}.key")
        _write(paths[1], _key_pem(key), secret=True)
        _write(paths[0], cert.public_bytes(serialization.Encoding.PEM), secret=False)
        written.hosts[host] = paths
    return written


@dataclass(frozen=True)
class Authority:
    """Where the CA's key is kept (default: ``ca/`` under the hosts' folder) and the passphrase it is
    encrypted with (None: not encrypted); how long a new CA is valid."""

    folder: Path | None = None
    passphrase: bytes | None = None
    days: int = CA_DAYS

    def key_path(self, out: Path) -> Path:
        return (self.folder or out / CA_DIR) / f"{CA_NAME}.key"


def make_certs(
    out: Path,
    hosts: Sequence[str],
    *,
    alt_names: Mapping[str, Sequence[str]] | None = None,
    days: int = HOST_DAYS,
    authority: Authority | None = None,
    force: bool = False,
    now: datetime.datetime | None = None,
) -> Written:
    """A CA and one key + certificate per host in ``out``; ``alt_names``: more names or addresses a host
    is reached by (its own name is always one). The CA's certificate goes beside the hosts' files (every
    host needs it), its key into the authority's folder. Refuses (:class:`UsageError`, before writing
    anything) to overwrite a file unless ``force``."""
    auth = authority or Authority()
    names, extra = _check_request(out, hosts, alt_names, days, force)
    if not 1 <= auth.days <= 36500:
        raise UsageError(f"--ca-days must be within 1..36500, got {auth.days}")
    ca_files = [out / f"{CA_NAME}.pem", auth.key_path(out)]
    existing = [str(f) for f in ca_files if f.exists()]
    if existing and not force:
        raise UsageError(f"{', '.join(existing)} exist: give --force to replace them, or --add to use them")
    try:
        out.mkdir(parents=True, exist_ok=True)
        ca_files[1].parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: {exc.strerror or exc}") from None
    when = now or datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _certificate("teleview CA", ca_key, None, alt_names=(), days=auth.days, now=when)
    written = Written(ca_files[0], ca_files[1], {})
    _write(written.ca_key, _key_pem(ca_key, auth.passphrase), secret=True)
    ca_pem = ca.public_bytes(serialization.Encoding.PEM)
    _write(written.ca_cert, ca_pem, secret=False)
    _write(written.ca_key.with_name(f"{CA_NAME}.pem"), ca_pem, secret=False)  # beside its key, for --add
    return _issue(out, names, extra, (ca, ca_key), days=days, when=when, written=written)


def add_hosts(
    out: Path,
    hosts: Sequence[str],
    *,
    alt_names: Mapping[str, Sequence[str]] | None = None,
    days: int = HOST_DAYS,
    authority: Authority | None = None,
    force: bool = False,
    now: datetime.datetime | None = None,
) -> Written:
    """Keys and certificates for more hosts, signed by the CA already made for ``out`` (another vehicle
    or operator joins; the hosts that have theirs keep them). The CA's key is looked for in the
    authority's folder, then (files made before the folder was) beside the hosts'."""
    auth = authority or Authority()
    names, extra = _check_request(out, hosts, alt_names, days, force)
    key_path = auth.key_path(out)
    if not key_path.exists() and auth.folder is None and (out / f"{CA_NAME}.key").exists():
        key_path = out / f"{CA_NAME}.key"
    ca_paths = (out / f"{CA_NAME}.pem", key_path)
    try:
        ca, ca_key = load_key_pair(*ca_paths, password=auth.passphrase)
    except ValueError as exc:
        raise UsageError(f"--add: no CA to sign with in {key_path.parent}: {exc}") from None
    when = now or datetime.datetime.now(datetime.UTC)
    written = Written(ca_paths[0], ca_paths[1], {})
    return _issue(out, names, extra, (ca, ca_key), days=days, when=when, written=written)
