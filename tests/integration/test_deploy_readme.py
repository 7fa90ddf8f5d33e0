"""``deploy/README.md`` as a user follows it: its commands for the ground station and for the drone, run
as written on two hosts (network namespaces; each host sees a folder of the test's at /etc/teleview), with
only the ground station's address ``ground.example`` replaced by the test's."""

from __future__ import annotations

import os
import re
import shlex
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from teleview.common import keys
from teleview.deploy.namespaces import Hosts, RemoteProbe, available, etc_mount_point, hosts
from teleview.harness.processes import Process

pytestmark = pytest.mark.skipif(available() is not None, reason=f"{available()}")

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "deploy" / "README.md"
BLOCK = re.compile(r"^```sh host=(\w+)( service)?\n(.*?)^```", re.MULTILINE | re.DOTALL)
#: The line each service writes when it is up.
UP = {"router": r"router \S+: up", "sim-gimbal": "sim-gimbal: listening"}


#: The service user's uid and gid: one no account of the machine's has.
SERVICE_UID = 64213


def _uid(pid: int) -> int:
    """The real uid a process runs as."""
    status = Path(f"/proc/{pid}/status").read_text()
    return int(next(line for line in status.splitlines() if line.startswith("Uid:")).split()[1])


@dataclass(frozen=True)
class Step:
    host: str
    service: bool
    text: str


def steps(ground_address: str) -> list[Step]:
    found = [Step(m.group(1), bool(m.group(2)), m.group(3)) for m in BLOCK.finditer(README.read_text())]
    return [replace(s, text=s.text.replace("ground.example", ground_address)) for s in found]


def test_the_readme_has_a_step_for_each_part_in_order() -> None:
    services = [shlex.split(s.text)[1] for s in steps("x") if s.service]
    assert services == ["router", "sim-gimbal", "onboard", "ground", "operator"]
    assert {s.host for s in steps("x")} == {"ground", "drone"}


@pytest.fixture
def two_hosts(tmp_path: Path) -> Iterator[Hosts]:
    etc = tmp_path / "etc-teleview"
    # What the README's first step (the install, with sudo) makes: the user `teleview` (in the hosts' own
    # /etc/passwd and /etc/group) and the folders under /etc/teleview, root's and readable by its group.
    for folder in (etc, etc / "certs", etc / "zenoh"):
        folder.mkdir(mode=0o750, exist_ok=True)
        os.chown(folder, 0, SERVICE_UID)
        folder.chmod(0o750)
    with etc_mount_point(), hosts() as made:
        h = replace(made, etc=etc)
        h.service_user("teleview", SERVICE_UID)
        yield h


def test_the_deployment_readme_runs_as_written(two_hosts: Hosts) -> None:
    h = two_hosts
    procs: list[Process] = []
    observer = None
    try:
        for step in steps(h.ground_address("drone")):
            if not step.service:
                done = h.call(step.host, ["sh", "-e", "-c", step.text], cwd=ROOT)
                assert done.returncode == 0, f"on the {step.host}:\n{step.text}\n{done.stdout}{done.stderr}"
                continue
            argv = shlex.split(step.text)
            assert argv[0] == "teleview", step.text
            proc = h.run(step.host, argv[1:])
            procs.append(proc)
            proc.wait_for(UP.get(argv[1], rf"{argv[1]} uav1: up"), 60)
        for proc in procs:  # each service as the user `teleview`, reading its key as the README lets it
            uid = _uid(proc.proc.pid)
            assert uid == SERVICE_UID, f"{proc.command[0]} runs as uid {uid}, not teleview's {SERVICE_UID}"
        onboard = next(p for p in procs if p.command[0] == "onboard")
        onboard.wait_for(r"reached the peer at tls/", 30)
        # The ground station's view of it, through the router, as the ground's own certificate sees it.
        assert h.etc is not None
        observer = RemoteProbe(
            h, "ground", connect="tls/127.0.0.1:7447", zenoh_config="/etc/teleview/zenoh/ground.json5"
        )
        observer.watch(keys.view("uav1", "composite"))
        observer.wait_count(keys.view("uav1", "composite"), 5, 90)
    except AssertionError as exc:
        tails = "\n".join(f"--- {p.command[0]}:\n{p.tail(12)}" for p in procs)
        raise AssertionError(f"{exc}\n{tails}") from None
    finally:
        if observer is not None:
            observer.close()
        codes = {p.command[0]: p.stop(30) for p in reversed(procs)}
        assert all(c == 0 for c in codes.values()), codes
