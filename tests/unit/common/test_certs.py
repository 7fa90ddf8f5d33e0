"""``teleview deploy certs``: a CA and a key + certificate per host that Zenoh's mutual TLS accepts — and
refuses for a host of another CA; keys 0600, nothing overwritten unless asked."""

from __future__ import annotations

import json
import socket
import stat
import threading
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from teleview.common.certs import Authority, add_hosts, make_certs
from teleview.common.config import UsageError
from teleview.common.session import session_config
from teleview.harness.processes import LOOPBACK, free_port, run_teleview


def load(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_each_host_gets_a_certificate_of_the_ca_with_its_name(tmp_path: Path) -> None:
    written = make_certs(tmp_path, ["drone1", "ground"], alt_names={"ground": ["127.0.0.1", "gs.local"]})
    ca = load(written.ca_cert)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for host, (cert_path, key_path) in written.hosts.items():
        cert = load(cert_path)
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == host
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usage)
        assert stat.S_IMODE(key_path.stat().st_mode) == 0o600
    assert stat.S_IMODE(written.ca_key.stat().st_mode) == 0o600
    san = load(written.hosts["ground"][0]).extensions.get_extension_for_class(x509.SubjectAlternativeName)
    assert san.value.get_values_for_type(x509.DNSName) == ["ground", "gs.local"]
    assert [str(a) for a in san.value.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]


def test_nothing_is_overwritten_unless_asked(tmp_path: Path) -> None:
    first = make_certs(tmp_path, ["drone1"])
    before = first.hosts["drone1"][0].read_bytes()
    with pytest.raises(UsageError, match=r"drone1.pem, .*drone1.key exist: give --force"):
        make_certs(tmp_path, ["drone1"])
    assert first.hosts["drone1"][0].read_bytes() == before
    again = make_certs(tmp_path, ["drone1"], force=True)
    assert again.hosts["drone1"][0].read_bytes() != before


@pytest.mark.parametrize(
    ("hosts", "alt", "days", "message"),
    [
        ([], {}, 365, "name at least one host"),
        (["ca"], {}, 365, "'ca' is not a host name"),
        (["a/b"], {}, 365, "'a/b' is not a host name"),
        (["g", "g"], {}, 365, "a host named twice"),
        (["g"], {"h": ["x"]}, 365, "--san: h is not among --hosts"),
        (["g"], {}, 0, "--days must be within 1..3650"),
    ],
)
def test_bad_input_is_named_before_anything_is_written(
    tmp_path: Path, hosts: list[str], alt: dict[str, list[str]], days: int, message: str
) -> None:
    with pytest.raises(UsageError, match=message):
        make_certs(tmp_path / "out", hosts, alt_names=alt, days=days)
    assert not (tmp_path / "out").exists()


def tls_config(listen: str | None, connect: str | None, ca: Path, me: tuple[Path, Path]) -> zenoh.Config:
    cfg = session_config(listen=[listen] if listen else [], connect=[connect] if connect else [])
    settings = {
        "root_ca_certificate": str(ca),
        "enable_mtls": True,
        "connect_certificate": str(me[0]),
        "connect_private_key": str(me[1]),
    }
    if listen:
        settings |= {"listen_certificate": str(me[0]), "listen_private_key": str(me[1])}
    cfg.insert_json5("transport/link/tls", json.dumps(settings))
    return cfg


@pytest.mark.parametrize("protocol", ["tls", "quic"])
def test_zenohs_mutual_tls_takes_a_host_of_the_ca_and_refuses_one_of_another(
    tmp_path: Path, protocol: str
) -> None:
    """Over TLS on TCP and over QUIC (which reads the same keys)."""
    ours = make_certs(tmp_path / "ours", ["ground", "drone1"], alt_names={"ground": [LOOPBACK]})
    theirs = make_certs(tmp_path / "theirs", ["intruder"])
    kind = socket.SOCK_DGRAM if protocol == "quic" else socket.SOCK_STREAM
    endpoint = f"{protocol}/{LOOPBACK}:{free_port(kind)}"
    ground = zenoh.open(tls_config(endpoint, None, ours.ca_cert, ours.hosts["ground"]))
    drone = zenoh.open(tls_config(None, endpoint, ours.ca_cert, ours.hosts["drone1"]))
    intruder = zenoh.open(tls_config(None, endpoint, ours.ca_cert, theirs.hosts["intruder"]))
    token = ground.liveliness().declare_token("teleview/ground/health/tls-test")
    seen = {name: threading.Event() for name in ("drone", "intruder")}
    subscribers = [
        session.liveliness().declare_subscriber(
            "teleview/ground/health/tls-test", lambda _sample, e=seen[name]: e.set(), history=True
        )
        for name, session in (("drone", drone), ("intruder", intruder))
    ]
    try:
        assert seen["drone"].wait(20), "the drone, of the CA, never saw the ground"
        # The intruder has had as long as the drone, trying every 250 ms: no session, nothing seen.
        assert not seen["intruder"].is_set() and list(intruder.info.peers_zid()) == []
        assert len(list(ground.info.peers_zid())) == 1
    finally:
        for entity in (*subscribers, token):
            entity.undeclare()
        for session in (intruder, drone, ground):
            session.close()


def test_the_command_writes_the_files_and_says_where(tmp_path: Path) -> None:
    done = run_teleview("deploy", "certs", "--out", str(tmp_path), "--hosts", "drone1,ground")
    assert done.returncode == 0, done.stderr
    assert {p.name for p in tmp_path.iterdir()} == {
        "ca",  # the CA's key, in a folder of its own
        "ca.pem",
        "drone1.pem",
        "drone1.key",
        "ground.pem",
        "ground.key",
    }
    assert {p.name for p in (tmp_path / "ca").iterdir()} == {"ca.pem", "ca.key"}
    assert stat.S_IMODE((tmp_path / "ca").stat().st_mode) == 0o700
    assert "drone1:" in done.stdout and "keep it off the hosts" in done.stdout


def test_the_ca_outlives_its_hosts_and_no_host_outlives_the_ca(tmp_path: Path) -> None:
    """The CA for ten years, a host for one (the whole fleet does not expire on one day); a host asked
    for longer than its CA has left is cut at the CA's expiry."""
    written = make_certs(tmp_path, ["drone1"])
    ca, drone = load(written.ca_cert), load(written.hosts["drone1"][0])
    assert (ca.not_valid_after_utc - ca.not_valid_before_utc).days >= 3649
    assert 364 <= (drone.not_valid_after_utc - drone.not_valid_before_utc).days <= 366
    short = make_certs(tmp_path / "short", ["drone1"], authority=Authority(days=30))
    long_host = add_hosts(tmp_path / "short", ["drone2"], days=3650).hosts["drone2"][0]
    assert load(long_host).not_valid_after_utc == load(short.ca_cert).not_valid_after_utc


def test_the_ca_key_is_in_no_host_bundle_and_may_be_encrypted(tmp_path: Path) -> None:
    """The hosts' folder holds each host's pair and the CA's certificate, never its key; the key can be
    kept elsewhere (--ca-dir) and encrypted, and signs new hosts only with the passphrase."""
    keep = tmp_path / "offline"
    authority = Authority(keep, b"correct horse")
    written = make_certs(tmp_path / "hosts", ["drone1", "ground"], authority=authority)
    assert written.ca_key == keep / "ca.key"
    ca_pem = written.ca_key.read_bytes()
    assert b"ENCRYPTED PRIVATE KEY" in ca_pem
    for path in (tmp_path / "hosts").rglob("*"):
        assert not path.is_file() or path.read_bytes() != ca_pem, path
    with pytest.raises(UsageError, match="--add: no CA to sign with"):
        add_hosts(tmp_path / "hosts", ["drone2"], authority=Authority(keep))  # no passphrase
    added = add_hosts(tmp_path / "hosts", ["drone2"], authority=authority)
    load(added.hosts["drone2"][0]).verify_directly_issued_by(load(written.ca_cert))


def test_a_host_may_only_sign_and_the_ca_only_certify(tmp_path: Path) -> None:
    written = make_certs(tmp_path, ["drone1"])
    host = load(written.hosts["drone1"][0]).extensions.get_extension_for_class(x509.KeyUsage).value
    assert host.digital_signature and not (host.key_agreement or host.key_encipherment or host.key_cert_sign)
    ca = load(written.ca_cert).extensions.get_extension_for_class(x509.KeyUsage).value
    assert ca.key_cert_sign and ca.crl_sign and not ca.digital_signature


def test_a_host_added_later_is_signed_by_the_same_ca_and_the_others_keep_theirs(tmp_path: Path) -> None:
    first = make_certs(tmp_path, ["ground", "drone1"])
    drone1 = first.hosts["drone1"][0].read_bytes()
    with pytest.raises(UsageError, match=r"ca.pem, .*ca.key exist: give --force to replace them, or --add"):
        make_certs(tmp_path, ["drone2"])
    added = add_hosts(tmp_path, ["drone2"], alt_names={"drone2": ["10.0.0.2"]})
    load(added.hosts["drone2"][0]).verify_directly_issued_by(load(first.ca_cert))
    assert first.hosts["drone1"][0].read_bytes() == drone1
    assert stat.S_IMODE(added.hosts["drone2"][1].stat().st_mode) == 0o600
    with pytest.raises(UsageError, match=r"drone2.pem, .*drone2.key exist"):
        add_hosts(tmp_path, ["drone2"])
    with pytest.raises(UsageError, match="--add: no CA to sign with in"):
        add_hosts(tmp_path / "elsewhere", ["drone3"])


def test_zenohs_tls_listener_speaks_tls_1_3_with_mutual_authentication(tmp_path: Path) -> None:
    """Python's own TLS client against a Zenoh TLS listener: TLS 1.3 with the host's certificate is taken;
    TLS 1.2 is refused, and so is a handshake without a client certificate."""
    import ssl  # noqa: PLC0415

    ours = make_certs(tmp_path / "ours", ["ground", "drone1"], alt_names={"ground": [LOOPBACK]})
    port = free_port()
    ground = zenoh.open(tls_config(f"tls/{LOOPBACK}:{port}", None, ours.ca_cert, ours.hosts["ground"]))

    def handshake(version: ssl.TLSVersion, cert: tuple[Path, Path] | None) -> str:
        context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
        context.load_verify_locations(ours.ca_cert)
        context.minimum_version = context.maximum_version = version
        if cert is not None:
            context.load_cert_chain(*cert)
        with (
            socket.create_connection((LOOPBACK, port), timeout=10) as raw,
            context.wrap_socket(raw, server_hostname=LOOPBACK) as tls,
        ):
            if cert is None:  # TLS 1.3 sends the refusal of a missing certificate after the handshake
                tls.settimeout(5)
                if not tls.recv(1):  # closed without an alert: refused all the same
                    raise ConnectionError("closed")
            return str(tls.version())

    try:
        assert handshake(ssl.TLSVersion.TLSv1_3, ours.hosts["drone1"]) == "TLSv1.3"
        with pytest.raises(ssl.SSLError):
            handshake(ssl.TLSVersion.TLSv1_2, ours.hosts["drone1"])
        with pytest.raises((ssl.SSLError, ConnectionError)):
            handshake(ssl.TLSVersion.TLSv1_3, None)
    finally:
        ground.close()
