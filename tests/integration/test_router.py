"""``teleview router`` and the deployment's Zenoh files: the router forwards between clients (which peers
do not do for one another), and every file in ``deploy/zenoh/`` is one Zenoh reads, the router's with
mutual TLS and a deny-by-default access control."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from teleview.common.config import ConfigError
from teleview.common.session import base_config, open_session
from teleview.common.testing import LOOPBACK, Process, free_port

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"


@pytest.mark.parametrize("name", ["ground-router", "onboard", "ground", "operator", "servo"])
def test_every_deployment_file_is_one_zenoh_reads(name: str) -> None:
    config = base_config(str(DEPLOY / f"{name}.json5"))
    tls = json.loads(config.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == "/etc/teleview/certs/ca.pem"
    mode = json.loads(config.get_json("mode"))
    assert mode == ("router" if name == "ground-router" else "client")
    if name == "ground-router":
        acl = json.loads(config.get_json("access_control"))
        assert acl["enabled"] is True and acl["default_permission"] == "deny"


def test_the_router_forwards_between_two_clients() -> None:
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    router = Process(["router", "--listen", endpoint])
    try:
        router.wait_for(r"router \S+: up", 60)
        got = threading.Event()
        receiver = open_session(connect=[endpoint], mode="client")
        sender = open_session(connect=[endpoint], mode="client")
        try:
            sub = receiver.declare_subscriber("teleview/uav1/health/test", lambda _sample: got.set())
            token = receiver.liveliness().declare_token("teleview/uav1/health/receiver")
            ready = threading.Event()
            watch = sender.liveliness().declare_subscriber(
                "teleview/uav1/health/receiver", lambda _sample: ready.set(), history=True
            )
            assert ready.wait(20), "the sender never saw the receiver through the router"
            sender.put("teleview/uav1/health/test", b"x")
            assert got.wait(10), "the put did not reach the other client"
            for entity in (watch, token, sub):
                entity.undeclare()
        finally:
            sender.close()
            receiver.close()
    finally:
        assert router.stop(15) == 0, router.tail()


def test_a_router_file_that_zenoh_refuses_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "router.json5"
    bad.write_text("{ mode: 'router', acces_control: {} }")
    with pytest.raises(ConfigError, match=r"--config .*router.json5: .*acces_control"):
        base_config(str(bad), flag="--config")
