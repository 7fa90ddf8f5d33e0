"""A certificate that expires closes its link (``close_link_on_expiration``), and the service says why:
the log names the expired certificate, and so does its health's ``problem`` while it has no router."""

from __future__ import annotations

import datetime
import json
import time
from pathlib import Path

from teleview.common.certs import add_hosts, make_certs
from teleview.harness.processes import LOOPBACK, Process, free_port, run_teleview

#: How long the operator's certificate is valid after it is made: time to start and reach the router.
VALID_S = 15


def tls_file(path: Path, mode: str, ca: Path, cert: tuple[Path, Path], role: str) -> Path:
    tls = {
        "root_ca_certificate": str(ca),
        "enable_mtls": True,
        "close_link_on_expiration": True,
        f"{role}_certificate": str(cert[0]),
        f"{role}_private_key": str(cert[1]),
    }
    path.write_text(json.dumps({"mode": mode, "transport": {"link": {"tls": tls}}}))
    return path


def test_an_expiring_certificate_closes_the_link_and_the_service_says_why(tmp_path: Path) -> None:
    certs = make_certs(tmp_path / "certs", ["ground"], alt_names={"ground": [LOOPBACK]})
    soon = datetime.datetime.now(datetime.UTC) - datetime.timedelta(days=1, seconds=-VALID_S)
    short = add_hosts(tmp_path / "certs", ["operator1"], days=1, now=soon).hosts["operator1"]
    endpoint = f"tls/{LOOPBACK}:{free_port()}"
    router_file = tls_file(
        tmp_path / "router.json5", "router", certs.ca_cert, certs.hosts["ground"], "listen"
    )
    client_file = tls_file(tmp_path / "operator.json5", "client", certs.ca_cert, short, "connect")
    router = Process(["router", "--config", str(router_file), "--listen", endpoint])
    operator = None
    try:
        router.wait_for(r"router \S+: up", 60)
        operator = Process(
            [
                "operator",
                "--zenoh-config",
                str(client_file),
                "--connect",
                endpoint,
                "--http",
                f"{LOOPBACK}:{free_port()}",
            ]
        )
        operator.wait_for(rf"reached the peer at {endpoint}", 30)
        lost = operator.wait_for(rf"lost the peer at {endpoint}; waiting for it \((.*)\)", VALID_S + 30)
        assert lost.group(1).startswith("certificate operator1 expired at "), lost.group(0)
        # It tries again, and the router refuses the expired certificate: the reason stays what it says.
        operator.wait_for(rf"waiting for a peer at {endpoint} .*certificate operator1 expired at", 15)
    finally:
        codes = [p.stop(15) for p in (operator, router) if p is not None]
        assert codes == [0] * len(codes), f"{codes}\n{operator.tail() if operator else ''}\n{router.tail()}"


def test_a_client_with_no_router_says_why_and_exits_after_its_wait(tmp_path: Path) -> None:
    """No router at the endpoint: the service says what it waits for while it waits (its Zenoh file's
    ``connect/timeout_ms``, 2 s here; 30 s by default), then exits with the reason (systemd restarts it)."""
    client = tmp_path / "client.json5"
    client.write_text(json.dumps({"mode": "client", "connect": {"timeout_ms": 2000}}))
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"  # nobody listens
    started = time.monotonic()
    http = f"{LOOPBACK}:{free_port()}"
    done = run_teleview(
        "operator", "--zenoh-config", str(client), "--connect", endpoint, "--http", http, timeout=60
    )
    assert done.returncode == 2, done.stderr
    assert f"no router at {endpoint}: none answers (waited 2 s)" in done.stderr, done.stderr
    assert time.monotonic() - started < 30, "it waited longer than its file says"
