"""What a client tells about its own certificate when it has no router: missing, unreadable, not of the
CA, expired, or fine (then the router's side is named as the remaining possibility); and that is what its
health's ``problem`` says."""

from __future__ import annotations

import datetime
import json
import logging
from pathlib import Path

import pytest
import zenoh

from teleview.common.certs import add_hosts, make_certs
from teleview.common.peers import PeerWatch
from teleview.common.session import session_config
from teleview.common.tls_check import identity, no_router_reason


def config(ca: Path | None, cert: Path | None, key: Path | None, *, mtls: bool = True) -> zenoh.Config:
    cfg = zenoh.Config()
    tls: dict[str, object] = {"enable_mtls": mtls}
    for name, path in (
        ("root_ca_certificate", ca),
        ("connect_certificate", cert),
        ("connect_private_key", key),
    ):
        if path is not None:
            tls[name] = str(path)
    cfg.insert_json5("transport/link/tls", json.dumps(tls))
    return cfg


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("pki")
    ours = make_certs(tmp / "ours", ["drone1"])
    old = datetime.datetime.now(datetime.UTC) - datetime.timedelta(days=3)
    expired = add_hosts(tmp / "ours", ["drone9"], days=1, now=old).hosts["drone9"]
    theirs = make_certs(tmp / "theirs", ["drone1"]).hosts["drone1"]
    return {"ca": ours.ca_cert, "cert": ours.hosts["drone1"][0], "key": ours.hosts["drone1"][1],
            "expired": expired[0], "theirs": theirs[0], "missing": tmp / "missing.pem"}  # fmt: skip


def test_each_state_of_the_certificate_is_told(pki: dict[str, Path]) -> None:
    good = identity(config(pki["ca"], pki["cert"], pki["key"]))
    assert good is not None and good.usable() and good.status().startswith("drone1 valid until ")
    expired = identity(config(pki["ca"], pki["expired"], pki["key"]))
    assert expired is not None and not expired.usable()
    assert expired.status().startswith("certificate drone9 expired at ")
    other = identity(config(pki["ca"], pki["theirs"], pki["key"]))
    assert other is not None and "certificate drone1 is not of the CA" in other.status()
    missing = identity(config(pki["ca"], pki["missing"], pki["key"]))
    assert missing is not None and "missing.pem" in missing.status()
    none = identity(config(pki["ca"], None, None))
    assert none is not None and "no client certificate" in none.status()
    assert identity(config(None, None, None, mtls=False)) is None  # plain TCP: nothing to tell


def test_no_router_names_what_the_client_can_tell(pki: dict[str, Path]) -> None:
    where = ["tls/10.0.0.1:7447"]
    expired = identity(config(pki["ca"], pki["expired"], pki["key"]))
    assert no_router_reason(expired, where).startswith(
        "no router at tls/10.0.0.1:7447: certificate drone9 expired"
    )
    good = identity(config(pki["ca"], pki["cert"], pki["key"]))
    assert "refused drone1's certificate (a router of another CA) or its access" in no_router_reason(
        good, where
    )
    assert no_router_reason(None, where) == "no router at tls/10.0.0.1:7447: none answers"


def test_a_client_without_a_router_has_the_reason_in_its_health(pki: dict[str, Path]) -> None:
    session = zenoh.open(session_config())  # no endpoints: a session that reaches nobody
    expired = identity(config(pki["ca"], pki["expired"], pki["key"]))
    watch = PeerWatch(session, ["tls/127.0.0.1:1"], name="test", log=logging.getLogger("t"),
                      tls=expired, client=True)  # fmt: skip
    try:
        health = watch.health()
        assert health["routers"] == 0 and str(health["tls"]).startswith("certificate drone9 expired at ")
        assert str(health["problem"]).startswith("no router at tls/127.0.0.1:1: certificate drone9 expired")
    finally:
        session.close()
