"""Defence in depth: behind a router that lets everything through (no access control: misconfigured, or
another vehicle's), an onboard service that expects commands from ``operator1`` takes only its signed
ones; the rest are refused, counted by reason and logged with the sender they claimed. A command signed
before the service restarted is refused after it (another boot's), and so is one two seconds old."""

from __future__ import annotations

import json
import time
from pathlib import Path

from teleview.common import keys, messages
from teleview.common.certs import make_certs
from teleview.common.clock import RemoteClock
from teleview.common.command_auth import CommandSigner
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port

V = "uav1"


def test_onboard_takes_commands_only_from_the_senders_it_expects(tmp_path: Path) -> None:
    certs = make_certs(tmp_path / "certs", ["operator1", "viewer1"])
    theirs = make_certs(tmp_path / "theirs", ["operator1"])
    rig = tmp_path / "rig.yaml"
    rig.write_text(f"onboard:\n  command_senders: [operator1]\n  command_ca: {certs.ca_cert}\n")
    client = tmp_path / "client.json5"
    client.write_text(json.dumps({"mode": "client"}))
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    router = Process(["router", "--listen", endpoint])
    onboard = probe = None
    try:
        router.wait_for(r"router \S+: up", 60)
        onboard = Process(
            ["onboard", "--config", str(rig), "--zenoh-config", str(client), "--connect", endpoint]
        )
        onboard.wait_for(r"onboard uav1: up", 60)
        probe = Probe([endpoint], zenoh_config=str(client), mode="client")
        health = keys.health(V, "onboard")
        probe.watch(health)
        probe.wait_count(health, 1, 60)
        key = keys.gimbal_cmd(V)

        def command() -> bytes:
            return messages.encode(messages.GimbalCommand(sent_ns=time.time_ns(), yaw=5.0, source="test"))

        probe.put(key, command())  # unsigned
        for signer in (CommandSigner(*certs.hosts["viewer1"]), CommandSigner(*theirs.hosts["operator1"])):
            data = command()
            probe.put(key, data, attachment=signer.attachment(key, data))
        operator = CommandSigner(*certs.hosts["operator1"])
        clock = RemoteClock(keys.clock(V))  # the onboard's clock and boot, as the operator server keeps them
        assert clock.reach(probe.session, 10.0)
        data = command()
        signed = operator.attachment(key, data, receiver=clock)
        probe.put(key, data, attachment=signed)
        probe.put(key, data, attachment=signed)  # the same again: a recording played back

        def counters() -> dict[str, float | int | str]:
            return messages.decode(probe.since(health, 0)[-1][1], messages.Health).commands

        wanted = {
            "rejected_unsigned",
            "rejected_unexpected_sender",
            "rejected_unknown_sender",
            "rejected_replayed",
        }
        probe.wait_until(
            lambda: wanted <= set(counters()) and "accepted_rate" in counters(), 30, "the counters"
        )
        got = counters()
        assert got["accepted_rate"] == 1, got
        assert all(got[name] == 1 for name in wanted), got
        onboard.wait_for(r"gimbal command refused: unexpected_sender: viewer1 is not among operator1", 5)
        assert onboard.stop(30) == 0, onboard.tail()
        onboard = None
        first_boot = messages.decode(probe.since(health, 0)[-1][1], messages.Health).boot_id
        assert first_boot == clock.boot_id != "", (first_boot, clock.boot_id)  # its health names its boot
        after_restart(rig, client, endpoint, probe, recorded=(data, signed), pair=certs.hosts["operator1"])
        restarted = messages.decode(probe.since(health, 0)[-1][1], messages.Health).boot_id
        assert restarted not in ("", first_boot), (first_boot, restarted)
    finally:
        if probe is not None:
            probe.close()
        codes = [p.stop(30) for p in (onboard, router) if p is not None]
        assert codes == [0] * len(codes), onboard.tail() if onboard else router.tail()


def after_restart(
    rig: Path,
    client: Path,
    endpoint: str,
    probe: Probe,
    *,
    recorded: tuple[bytes, bytes],
    pair: tuple[Path, Path],
) -> None:
    """The onboard service restarted: the command recorded before is refused (another boot's), though the
    new service has no memory of its stamp; so is one signed for this boot but 2 s old; a fresh one is
    taken."""
    key, health = keys.gimbal_cmd(V), keys.health(V, "onboard")
    onboard = Process(["onboard", "--config", str(rig), "--zenoh-config", str(client), "--connect", endpoint])
    try:
        onboard.wait_for(r"onboard uav1: up", 60)
        since = time.monotonic()
        probe.wait_until(lambda: len(probe.since(health, since)) > 0, 60, "the restarted onboard's health")
        probe.put(key, recorded[0], attachment=recorded[1])
        clock = RemoteClock(keys.clock(V))
        assert clock.reach(probe.session, 10.0)
        old = RemoteClock(keys.clock(V))  # this boot, but a stamp two seconds old
        t0 = time.time_ns()
        old.estimator.add(t0, t0 - 2_000_000_000, t0 - 2_000_000_000, t0)
        old.boot_id = clock.boot_id
        data = messages.encode(messages.GimbalCommand(sent_ns=time.time_ns(), yaw=6.0, source="test"))
        probe.put(key, data, attachment=CommandSigner(*pair).attachment(key, data, receiver=old))
        data = messages.encode(messages.GimbalCommand(sent_ns=time.time_ns(), yaw=7.0, source="test"))
        probe.put(key, data, attachment=CommandSigner(*pair).attachment(key, data, receiver=clock))

        def counters() -> dict[str, float | int | str]:
            return messages.decode(probe.since(health, since)[-1][1], messages.Health).commands

        wanted = {"rejected_other_boot", "rejected_stale", "accepted_rate"}
        probe.wait_until(
            lambda: wanted <= set(counters()), 30, f"{wanted} in the restarted onboard's counters"
        )
        got = counters()
        assert got["rejected_other_boot"] == 1 and got["rejected_stale"] == 1 and got["accepted_rate"] == 1, (
            got
        )
    finally:
        assert onboard.stop(30) == 0, onboard.tail()
