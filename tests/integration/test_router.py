"""``teleview router`` and the deployment's Zenoh files: the router forwards between clients (which peers
do not do for one another), and every file in ``deploy/zenoh/`` is one Zenoh reads, the router's with
mutual TLS and a deny-by-default access control."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from teleview.common import keys
from teleview.common.certs import make_certs
from teleview.common.config import ConfigError
from teleview.common.session import base_config, open_session
from teleview.deploy.router_acl import Fleet, router_config
from teleview.harness.processes import LOOPBACK, Process, free_port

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


def test_the_shipped_router_file_is_the_generators_for_the_example_fleet() -> None:
    fleet = Fleet(
        vehicles={"uav1": "drone1"},
        stations=["ground"],
        operators=["operator1"],
        viewers=["viewer1"],
        cells={"cell1": "cell1"},
        cell_commanders=["ground"],  # the example cell takes its stop from the station (cell.yaml names it)
    )
    made = router_config(fleet, listen="tls/0.0.0.0:7447", certs="/etc/teleview/certs", host="ground")
    assert (DEPLOY / "ground-router.json5").read_text() == made, (
        "run: teleview deploy router-config ... --out"
    )


def client_file(path: Path, certs: Path, host: str) -> str:
    tls = {
        "root_ca_certificate": str(certs / "ca.pem"),
        "enable_mtls": True,
        "connect_certificate": str(certs / f"{host}.pem"),
        "connect_private_key": str(certs / f"{host}.key"),
    }
    path.write_text(json.dumps({"mode": "client", "transport": {"link": {"tls": tls}}}))
    return str(path)


def test_two_vehicles_through_one_router_each_on_its_own_keys(tmp_path: Path) -> None:
    """A drone may publish its own attitude and not the other vehicle's; an operator steers both; each
    drone hears the commands of its own vehicle only; the station sees both."""
    certs = tmp_path / "certs"
    make_certs(certs, ["ground", "drone1", "drone2", "operator1"], alt_names={"ground": [LOOPBACK]})
    fleet = Fleet(vehicles={"uav1": "drone1", "uav2": "drone2"}, stations=["ground"], operators=["operator1"])
    endpoint = f"tls/{LOOPBACK}:{free_port()}"
    config = tmp_path / "router.json5"
    config.write_text(router_config(fleet, listen=endpoint, certs=str(certs), host="ground"))
    router = Process(["router", "--config", str(config)])
    sessions = []
    try:
        router.wait_for(r"router \S+: up", 60)
        sessions = [
            open_session(connect=[endpoint], zenoh_config=client_file(tmp_path / f"{h}.json5", certs, h))
            for h in ("ground", "drone1", "drone2", "operator1")
        ]
        station, drone1, drone2, operator = sessions
        got: dict[str, list[str]] = {"station": [], "drone1": [], "drone2": []}
        payloads: dict[str, list[bytes]] = {who: [] for who in got}
        lock = threading.Lock()

        def note(who: str) -> Callable[[zenoh.Sample], None]:
            def on_sample(sample: zenoh.Sample) -> None:
                with lock:
                    got[who].append(str(sample.key_expr))
                    payloads[who].append(sample.payload.to_bytes())

            return on_sample

        subs = [
            # One per vehicle, as the ground declares them: teleview/*/... is wider than what it may read.
            *(
                station.declare_subscriber(f"teleview/{v}/gimbal/attitude", note("station"))
                for v in ("uav1", "uav2")
            ),
            drone1.declare_subscriber("teleview/uav1/gimbal/cmd", note("drone1")),
            drone1.declare_subscriber("teleview/uav2/gimbal/cmd", note("drone1")),  # refused: not its vehicle
            drone2.declare_subscriber("teleview/uav2/gimbal/cmd", note("drone2")),
        ]
        deadline = time.monotonic() + 30
        wanted = {"teleview/uav1/gimbal/attitude", "teleview/uav2/gimbal/attitude"}
        while not (wanted <= set(got["station"]) and got["drone1"] and got["drone2"]):
            assert time.monotonic() < deadline, got  # puts until the declarations went round the router
            drone1.put("teleview/uav1/gimbal/attitude", b"a")
            drone1.put("teleview/uav2/gimbal/attitude", b"impersonation")  # refused at the router
            drone2.put("teleview/uav2/gimbal/attitude", b"a")
            for v in ("uav1", "uav2"):
                operator.put(f"teleview/{v}/gimbal/cmd", b"c")
            time.sleep(0.1)  # the next round of puts, until the router has forwarded each kind
        with lock:
            assert set(got["drone1"]) == {"teleview/uav1/gimbal/cmd"}, got
            assert set(got["drone2"]) == {"teleview/uav2/gimbal/cmd"}, got
            assert b"impersonation" not in payloads["station"], "drone1 published as uav2"
        for sub in subs:
            sub.undeclare()
    finally:
        for session in sessions:
            session.close()
        assert router.stop(15) == 0, router.tail()


def test_each_role_puts_only_what_it_may_through_a_live_router(tmp_path: Path) -> None:
    """Through a real router with the generated access control: a viewer's forged composite, a station's
    servo command (the station is not a cell commander) and an operator's display delay are refused,
    while the same puts from the hosts that may make them arrive (so the refusals are not a declaration
    that has not gone round yet)."""
    certs = tmp_path / "certs"
    hosts = ["ground", "drone1", "operator1", "viewer1", "cellhost", "commander1", "study1"]
    make_certs(certs, hosts, alt_names={"ground": [LOOPBACK]})
    fleet = Fleet(
        vehicles={"uav1": "drone1"},
        stations=["ground"],
        operators=["operator1"],
        viewers=["viewer1"],
        cells={"cell1": "cellhost"},
        cell_commanders=["commander1"],
        studies=["study1"],
    )
    endpoint = f"tls/{LOOPBACK}:{free_port()}"
    config = tmp_path / "router.json5"
    config.write_text(router_config(fleet, listen=endpoint, certs=str(certs), host="ground"))
    router = Process(["router", "--config", str(config)])
    sessions: dict[str, zenoh.Session] = {}
    try:
        router.wait_for(r"router \S+: up", 60)
        for h in hosts:
            sessions[h] = open_session(
                connect=[endpoint], zenoh_config=client_file(tmp_path / f"{h}.json5", certs, h)
            )
        got: dict[str, list[bytes]] = {"view": [], "servo": [], "delay": []}
        lock = threading.Lock()

        def note(what: str) -> Callable[[zenoh.Sample], None]:
            def on_sample(sample: zenoh.Sample) -> None:
                with lock:
                    got[what].append(sample.payload.to_bytes())

            return on_sample

        subs = [
            sessions["operator1"].declare_subscriber(keys.view("uav1"), note("view")),
            sessions["cellhost"].declare_subscriber(keys.servo_cmd("cell1"), note("servo")),
            sessions["ground"].declare_subscriber(keys.display_delay("uav1"), note("delay")),
        ]
        puts = [
            ("viewer1", keys.view("uav1"), b"forged"),
            ("ground", keys.view("uav1"), b"ok"),
            ("ground", keys.servo_cmd("cell1"), b"forged"),
            ("commander1", keys.servo_cmd("cell1"), b"ok"),
            ("operator1", keys.display_delay("uav1"), b"forged"),
            ("study1", keys.display_delay("uav1"), b"ok"),
        ]
        deadline = time.monotonic() + 30
        while not all(b"ok" in got[w] for w in got):
            assert time.monotonic() < deadline, got  # puts until the declarations went round the router
            for host, key, payload in puts:
                sessions[host].put(key, payload)
            time.sleep(0.1)  # the next round of puts, until each allowed one arrived
        with lock:
            forged_arrived = {w: b"forged" in got[w] for w in got}
        assert forged_arrived == {"view": False, "servo": False, "delay": False}, forged_arrived
        for sub in subs:
            sub.undeclare()
    finally:
        for session in sessions.values():
            session.close()
        assert router.stop(15) == 0, router.tail()
