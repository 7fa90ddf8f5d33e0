"""The deployment of ``deploy/`` on two hosts (network namespaces this test makes): the drone runs
sim-gimbal and onboard, the ground station the router, ground and operator; the radio link between them
goes through Toxiproxy; every link is TLS with mutual authentication and the router's access control
decides who may do what. A third host is the intruder."""

from __future__ import annotations

import datetime
import math
import os
import stat
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from teleview.common import keys, messages
from teleview.common.certs import make_certs
from teleview.common.geometry import euler_from_quat
from teleview.deploy.deployment import install_zenoh_files
from teleview.deploy.namespaces import Hosts, RemoteProbe, available, hosts
from teleview.harness.processes import Process

pytestmark = pytest.mark.skipif(available() is not None, reason=f"{available()}")

V = "uav1"
RADIO_PORT = 17447
ROUTER = "tls/127.0.0.1:7447"


@dataclass
class Deployment:
    hosts: Hosts
    etc: Path
    zenoh: dict[str, Path]
    processes: dict[str, Process]
    observer: RemoteProbe
    toxiproxy_api: str

    def explain(self) -> str:
        return "\n".join(f"--- {name}:\n{proc.tail(15)}" for name, proc in self.processes.items())

    def onboard_health(self) -> messages.Health:
        data = self.observer.last(keys.health(V, "onboard"))
        assert data is not None, "no onboard health seen"
        return messages.decode(data, messages.Health)

    def yaw(self) -> float:
        """The gimbal's yaw, degrees, from its latest attitude sample."""
        data = self.observer.last(keys.gimbal_attitude(V))
        assert data is not None, "no attitude seen"
        sample = messages.decode(data, messages.AttitudeSample)
        return math.degrees(euler_from_quat(sample.q)[0])


def write_client_config(path: Path, ca: Path | None, cert: tuple[Path, Path] | None) -> Path:
    """A client's Zenoh file of the intruder's making: TLS to the router, with what it has."""
    tls = {"verify_name_on_connect": False}  # it takes any router it reaches
    if ca is not None:
        tls["root_ca_certificate"] = str(ca)
    if cert is not None:
        tls |= {"connect_certificate": str(cert[0]), "connect_private_key": str(cert[1]), "enable_mtls": True}
    import json  # noqa: PLC0415

    path.write_text(json.dumps({"mode": "client", "transport": {"link": {"tls": tls}}}))
    return path


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    tmp = tmp_path_factory.mktemp("two-hosts")
    etc = tmp / "etc-teleview"
    with hosts() as h:
        radio = h.ground_address("drone")
        make_certs(
            etc / "certs",
            ["ground", "drone1", "operator1", "viewer1", "cell1"],
            alt_names={"ground": ["127.0.0.1", radio]},
        )
        zenoh = install_zenoh_files(etc, radio)
        # Behind the router's access control, the drone's own check: gimbal commands signed by operator1.
        rig = etc / "rig.yaml"
        rig.write_text("onboard:\n  command_senders: [operator1]\n")
        cell = etc / "cell.yaml"  # the servo cell on the ground network: its arm simulated, stopped by ground
        cell.write_text("servo:\n  vision: pose\n  command_senders: [ground]\n")
        procs: dict[str, Process] = {}
        observer: RemoteProbe | None = None
        try:
            procs["router"] = h.run("ground", ["router", "--config", str(zenoh["ground-router"])])
            procs["router"].wait_for(r"router \S+: up", 60)
            procs["netem"] = h.run(
                "ground",
                [
                    "netem",
                    "proxy",
                    "--link",
                    f"radio={radio}:{RADIO_PORT},127.0.0.1:7447",
                    "--latency-ms",
                    "10",
                ],
            )
            api = procs["netem"].wait_for(r"Toxiproxy API at (\S+)", 30).group(1)
            procs["netem"].wait_for(r"radio .* each way", 30)
            procs["sim-gimbal"] = h.run(
                "drone", ["sim-gimbal", "--listen", "udp:127.0.0.1:14550", "--lag-s", "0.02"]
            )
            procs["sim-gimbal"].wait_for("sim-gimbal: listening", 30)
            procs["onboard"] = h.run(
                "drone",
                [
                    "onboard",
                    "--config", str(rig),
                    "--zenoh-config", str(zenoh["onboard"]),
                    "--connect", f"tls/{radio}:{RADIO_PORT}",
                    "--gimbal", "udp:127.0.0.1:14550",
                    "--ptz-fps", "10", "--omni-fps", "5",
                ],
            )  # fmt: skip
            procs["ground"] = h.run(
                "ground",
                ["ground", "--zenoh-config", str(zenoh["ground"]), "--connect", ROUTER, "--size", "320x180"],
            )
            procs["operator"] = h.run(
                "ground",
                [
                    "operator",
                    "--zenoh-config",
                    str(zenoh["operator"]),
                    "--connect",
                    ROUTER,
                    "--http",
                    "127.0.0.1:8080",
                ],
            )
            procs["servo"] = h.run(
                "ground",
                ["servo", "--config", str(cell), "--zenoh-config", str(zenoh["servo"]), "--connect", ROUTER],
            )
            for name in ("onboard", "ground", "operator"):
                procs[name].wait_for(rf"{name} {V}: up", 60)
            procs["servo"].wait_for(r"servo cell1: up", 60)
            observer = RemoteProbe(h, "ground", connect=ROUTER, zenoh_config=str(zenoh["ground"]))
            for key in (
                keys.camera(V, "ptz", "h264"),
                keys.gimbal_attitude(V),
                keys.view(V, "composite"),
                keys.health(V, "onboard"),
                keys.gimbal_cmd(V),
                keys.servo_cmd("cell1"),
                keys.servo_state("cell1"),
            ):
                observer.watch(key)
            yield Deployment(h, etc, zenoh, procs, observer, api)
        finally:
            if observer is not None:
                observer.close()
            codes = {name: procs[name].stop(30) for name in reversed(list(procs))}
            assert all(code == 0 for code in codes.values()), f"{codes}\n" + "\n".join(
                f"--- {n}:\n{p.tail(20)}" for n, p in procs.items()
            )


def test_frames_attitude_and_the_composite_flow_drone_to_router_to_ground(deployment: Deployment) -> None:
    o = deployment.observer
    try:
        o.wait_count(keys.camera(V, "ptz", "h264"), 3, 90)
        o.wait_count(keys.gimbal_attitude(V), 50, 30)
        o.wait_count(keys.view(V, "composite"), 5, 90)
        o.wait_count(keys.health(V, "onboard"), 1, 30)
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{deployment.explain()}") from None
    peers = deployment.onboard_health().peers
    assert peers["reached"] == 1 and peers["routers"] == 1 and peers["problem"] == "", peers
    assert str(peers["tls"]).startswith("drone1 valid until "), peers


def command(yaw_deg_s: float) -> bytes:
    return messages.encode(messages.GimbalCommand(sent_ns=time.time_ns(), yaw=yaw_deg_s, source="intruder"))


@pytest.fixture
def intruder_config(deployment: Deployment, tmp_path: Path, request: pytest.FixtureRequest) -> Path:
    """The intruder's Zenoh file for each case: (a) no certificate, (b) one of another CA with the name
    of a host that may steer, (c) the deployment's own certificate for a viewer."""
    ca = deployment.etc / "certs" / "ca.pem"  # a CA's certificate is no secret
    case = request.param
    if case == "no-certificate":
        return write_client_config(tmp_path / "intruder.json5", ca, None)
    if case == "another-ca":
        theirs = make_certs(tmp_path / "theirs", ["operator1"])
        return write_client_config(tmp_path / "intruder.json5", ca, theirs.hosts["operator1"])
    certs = deployment.etc / "certs"
    return write_client_config(
        tmp_path / "intruder.json5", ca, (certs / "viewer1.pem", certs / "viewer1.key")
    )


@pytest.mark.parametrize("intruder_config", ["no-certificate", "another-ca", "viewer"], indirect=True)
def test_the_intruder_cannot_steer_or_stop_and_sees_at_most_the_views(
    deployment: Deployment, intruder_config: Path, request: pytest.FixtureRequest
) -> None:
    d, o = deployment, deployment.observer
    case = request.node.callspec.params["intruder_config"]
    composite, video = keys.view(V, "composite"), keys.camera(V, "ptz", "h264")
    o.wait_count(keys.health(V, "onboard"), 1, 60)
    o.wait_count(composite, 1, 90)
    accepted = {k: v for k, v in d.onboard_health().commands.items() if k.startswith("accepted_")}
    yaw, commands, stops = d.yaw(), o.count(keys.gimbal_cmd(V)), o.count(keys.servo_cmd("cell1"))
    intruder = RemoteProbe(
        d.hosts,
        "intruder",
        connect=f"tls/{d.hosts.ground_address('intruder')}:7447",
        zenoh_config=str(intruder_config),
    )
    try:
        intruder.watch(composite)
        intruder.watch(video)
        intruder.watch("teleview/**")
        if case == "viewer":
            intruder.wait_count(composite, 3, 60)  # its session is up: the router serves it the views
        for key in (keys.gimbal_cmd(V), "teleview/**", "teleview/uav1/**", "teleview/uav1/gimbal/*"):
            intruder.put(key, command(40.0))
        stop = messages.ServoCommand(action="stop", source="intruder", reason="test")
        intruder.put(keys.servo_cmd("cell1"), messages.encode(stop))
        # A window for the refused puts to show if they were not refused: the next ten composites, which
        # travel the same router (and whose pictures would show the gimbal turning at 40 deg/s).
        o.wait_count(composite, o.count(composite) + 10, 60)
        o.wait_count(keys.health(V, "onboard"), o.count(keys.health(V, "onboard")) + 1, 30)
        assert o.count(keys.gimbal_cmd(V)) == commands, "an intruder's command reached the ground"
        assert o.count(keys.servo_cmd("cell1")) == stops, "an intruder's stop reached the cell's keys"
        o.wait_count(keys.servo_state("cell1"), o.count(keys.servo_state("cell1")) + 2, 30)
        state = messages.decode(o.last(keys.servo_state("cell1")) or b"", messages.ServoState)
        assert state.stopped is None or "intruder" not in state.stopped, f"the servo stopped: {state.stopped}"
        after = {k: v for k, v in d.onboard_health().commands.items() if k.startswith("accepted_")}
        assert after == accepted, "the onboard service took a command"
        assert abs(d.yaw() - yaw) < 0.5, f"the gimbal moved: yaw {yaw:.2f} -> {d.yaw():.2f} deg"
        if case == "viewer":
            assert intruder.routers() == 1
            assert intruder.count(video) == 0, "a viewer received camera video"
            views = {keys.view(V, "composite"), keys.view(V, "delayed")}
            assert set(intruder.keys("teleview/**")) <= views, "a viewer received something besides the views"
        else:
            assert intruder.routers() == 0, "the router gave the intruder a session"
            assert intruder.count(composite) == intruder.count(video) == intruder.count("teleview/**") == 0
    finally:
        intruder.close()


def test_the_operator_page_steers_the_gimbal_through_the_router(
    deployment: Deployment, tmp_path: Path
) -> None:
    """Headless Chromium on the ground station's host opens the operator page; a held arrow key turns the
    drone's gimbal: page -> operator -> router -> (radio) -> onboard -> sim-gimbal, and back as attitude."""
    from playwright.sync_api import sync_playwright  # noqa: PLC0415 - browser tests only

    from teleview.harness.browser import CHROMIUM, CHROMIUM_ARGS  # noqa: PLC0415

    d, o = deployment, deployment.observer
    wrapper = tmp_path / "chromium-on-ground"  # Playwright talks to it over a pipe, whatever its network
    wrapper.write_text(f'#!/bin/sh\nexec {" ".join(d.hosts.prefix("ground"))} {CHROMIUM} "$@"\n')
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    o.wait_count(keys.gimbal_attitude(V), 10, 30)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(wrapper), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 960, "height": 540})
            page.goto(d.processes["operator"].page_url())
            page.wait_for_function("window.televiewStats.framesPainted > 3", timeout=90_000)
            yaw, accepted = d.yaw(), d.onboard_health().commands.get("accepted_rate", 0)
            page.keyboard.down("ArrowRight")
            deadline = time.monotonic() + 20
            while abs(d.yaw() - yaw) < 5.0:  # polls another host's probe; each answer is immediate
                assert time.monotonic() < deadline, (
                    f"the gimbal did not turn: yaw {yaw:.1f} -> {d.yaw():.1f} deg\n{d.explain()}"
                )
                time.sleep(0.1)
            page.keyboard.up("ArrowRight")
        finally:
            browser.close()
    o.wait_count(keys.health(V, "onboard"), o.count(keys.health(V, "onboard")) + 2, 30)
    assert d.onboard_health().commands.get("accepted_rate", 0) > accepted


def log_time(line: str) -> datetime.datetime:
    """When a service's log line was written (its first 23 characters; the hosts share one clock)."""
    return datetime.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")


def test_the_router_restarts_mid_flight_and_every_client_is_back_within_5_s(deployment: Deployment) -> None:
    """Last in this module: it restarts the router under the others. While the router is away the gimbal,
    turning at a commanded rate when the commands stopped reaching it, is stopped by its watchdog."""
    d, h, procs = deployment, deployment.hosts, deployment.processes
    pilot = RemoteProbe(h, "ground", connect=ROUTER, zenoh_config=str(d.zenoh["operator"]))
    steering = threading.Event()

    def steer() -> None:
        while not steering.wait(0.1):  # the operator's page sends at its input rate
            pilot.put(keys.gimbal_cmd(V), command(20.0), signed=True)

    sender = threading.Thread(target=steer, daemon=True)
    try:
        yaw = d.yaw()
        sender.start()
        deadline = time.monotonic() + 20
        while abs(d.yaw() - yaw) < 2.0:  # turning: polls the observer, which answers at once
            assert time.monotonic() < deadline, f"the gimbal did not turn\n{d.explain()}"
            time.sleep(0.1)
        marks = {name: len(procs[name].lines) for name in ("onboard", "ground", "operator")}
        assert procs["router"].stop(15) == 0, procs["router"].tail()
        for name, mark in marks.items():
            procs[name].wait_for(r"lost the peer at", 15, after=mark)
        procs["onboard"].wait_for(r"command watchdog: no command for", 10, after=marks["onboard"])
        marks = {name: len(procs[name].lines) for name in marks}
        procs["router"] = h.run("ground", ["router", "--config", str(d.zenoh["ground-router"])])
        up = log_time(procs["router"].wait_for(r"^.*router \S+: up", 60).group(0))
        for name, mark in marks.items():
            back = log_time(procs[name].wait_for(r"^.*reached the peer at", 30, after=mark).group(0))
            assert (back - up).total_seconds() <= 5.0, f"{name} back {back - up} after the router"
    finally:
        steering.set()
        sender.join(5)
        pilot.close()
    # The views flow again: drone -> router -> ground -> router -> observer.
    d.observer.wait_count(keys.view(V, "composite"), d.observer.count(keys.view(V, "composite")) + 5, 30)


def _client(d: Deployment, tmp_path: Path, host: str) -> Path:
    certs = d.etc / "certs"
    return write_client_config(
        tmp_path / f"{host}.json5", certs / "ca.pem", (certs / f"{host}.pem", certs / f"{host}.key")
    )


def test_a_viewer_may_not_forge_a_view_and_an_operator_may_not_set_the_display_delay(
    deployment: Deployment, tmp_path: Path
) -> None:
    """The router's rules by role, with the deployment's own certificates: what a viewer puts on the views
    (a picture the pilot would trust) and the display delay an operator's host puts (10 s, unsigned) never
    reach the ground; the operator's gimbal command beside them does."""
    d, o = deployment, deployment.observer
    forged = b"a picture forged by a viewer " + os.urandom(8)
    forged_views = [keys.view(V, "composite"), keys.view(V, "delayed"), keys.calibration(V)]
    for key in (*forged_views, keys.display_delay(V)):
        o.watch(key)
    viewer = RemoteProbe(d.hosts, "ground", connect=ROUTER, zenoh_config=str(_client(d, tmp_path, "viewer1")))
    operator = RemoteProbe(
        d.hosts, "ground", connect=ROUTER, zenoh_config=str(_client(d, tmp_path, "operator1"))
    )
    try:
        viewer.watch(keys.view(V, "composite"))
        viewer.wait_count(
            keys.view(V, "composite"), 3, 60
        )  # its session is up: the router serves it the views
        for key in forged_views:
            viewer.put(key, forged)
        delays = o.count(keys.display_delay(V))
        operator.put(
            keys.display_delay(V),
            messages.encode(messages.DisplayDelay(sent_ns=time.time_ns(), delay_s=10.0)),
        )
        # The operator's own right, after the refused puts, on the same router: its arrival bounds the wait.
        commands = o.count(keys.gimbal_cmd(V))
        operator.put(keys.gimbal_cmd(V), command(0.0))
        o.wait_count(keys.gimbal_cmd(V), commands + 1, 30)
        o.wait_count(keys.view(V, "composite"), o.count(keys.view(V, "composite")) + 10, 60)
        for key in forged_views:
            assert not o.seen(key, forged), f"a viewer's put on {key} reached the ground"
        assert o.count(keys.display_delay(V)) == delays, "an operator's display delay reached the ground"
    finally:
        viewer.close()
        operator.close()


def test_the_station_may_command_the_servo_only_where_the_router_names_it(
    deployment: Deployment, tmp_path: Path
) -> None:
    """A router whose access control names operator1, not the station, as the cells' commander: the
    station's servo command is refused, operator1's (sent after it) reaches the cell."""
    d = deployment
    config = tmp_path / "router.json5"
    made = d.hosts.call(
        "ground",
        ["teleview", "deploy", "router-config", "--vehicle", f"{V}=drone1", "--station", "ground",
         "--operator", "operator1", "--cell", "cell1=cell1", "--cell-commander", "operator1",
         "--listen", "tls/127.0.0.1:7449", "--certs", str(d.etc / "certs"), "--out", str(config)],
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    router = d.hosts.run("ground", ["router", "--config", str(config)])
    probes: list[RemoteProbe] = []
    try:
        router.wait_for(r"router \S+: up", 60)
        cell, station, operator = (
            RemoteProbe(
                d.hosts, "ground", connect="tls/127.0.0.1:7449", zenoh_config=str(_client(d, tmp_path, h))
            )
            for h in ("cell1", "ground", "operator1")
        )
        probes += [cell, station, operator]
        assert cell.routers() == station.routers() == operator.routers() == 1
        cell.watch(keys.servo_cmd("cell1"))
        ours = messages.encode(messages.ServoCommand(action="stop", source="station", reason="test"))
        theirs = messages.encode(messages.ServoCommand(action="stop", source="operator1", reason="test"))
        for _ in range(100):  # until the router has the cell's subscription: operator1's stop arrives
            station.put(keys.servo_cmd("cell1"), ours)
            operator.put(keys.servo_cmd("cell1"), theirs)
            if cell.seen(keys.servo_cmd("cell1"), theirs):
                break
            time.sleep(0.1)  # the pace of the retries, not a synchronisation: the arrival ends the loop
        assert cell.seen(keys.servo_cmd("cell1"), theirs), "operator1's stop never reached the cell"
        assert not cell.seen(keys.servo_cmd("cell1"), ours), "the station's servo command reached the cell"
    finally:
        for probe in probes:
            probe.close()
        assert router.stop(30) == 0, router.tail()
