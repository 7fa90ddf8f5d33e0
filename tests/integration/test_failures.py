"""Failures as a user meets them, with real processes: a port in use, an endpoint that cannot be parsed, a
peer that is not there, Ctrl-C, a demo whose child cannot start and a demo killed outright.

Bad input ends with one line on stderr naming what is wrong and exit status 2; a peer not up yet is
waited for (and said so); Ctrl-C stops any service within a second.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import select
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import aiohttp
import pytest

from teleview.common import keys, messages
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, free_ports, run_teleview

V = "uav1"
#: Bad input is refused before anything runs; the slowest part is Python's start-up on a loaded machine.
FAIL_TIMEOUT_S = 60.0
#: A service may take this long to come up on a loaded machine.
START_S = 60.0
#: Ctrl-C stops a service within a second here; a machine half as fast gets this much.
STOP_BOUND_S = 2.5


def assert_clean_failure(out: subprocess.CompletedProcess[str], *names: str) -> str:
    """Exit status 2 and one line on stderr that names each of ``names``, with no traceback."""
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert len(lines) == 1, out.stderr
    assert "Traceback" not in out.stderr
    for name in names:
        assert name in lines[0], (name, lines[0])
    return lines[0]


@contextlib.contextmanager
def taken_port(kind: int = socket.SOCK_STREAM) -> Iterator[int]:
    """A loopback port held by this test (listening, for TCP) while the block runs."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        if kind == socket.SOCK_STREAM:
            s.listen()
        yield int(s.getsockname()[1])


def bindable(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    """Whether nothing holds ``port`` (a closed connection's TIME_WAIT does not count)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((LOOPBACK, port))
        except OSError:
            return False
        return True


def stop_time(proc: Process) -> float:
    """SIGINT to the process group (Ctrl-C), and the seconds until the process has exited (status 0)."""
    started = time.monotonic()
    os.killpg(proc.proc.pid, signal.SIGINT)
    code = proc.proc.wait(30)
    elapsed = time.monotonic() - started
    assert proc.stop() == code == 0, (code, proc.lines[-10:])
    return elapsed


# -- 1. the operator's HTTP port in use --------------------------------------------------------------------
def test_operator_http_port_in_use_is_one_line_and_exit_2() -> None:
    with taken_port() as port:
        started = time.monotonic()
        out = run_teleview("operator", "--http", f"{LOOPBACK}:{port}", timeout=FAIL_TIMEOUT_S)
        elapsed = time.monotonic() - started
    line = assert_clean_failure(out, f"{LOOPBACK}:{port}")
    assert "in use" in line
    print(f"operator refused the taken port in {elapsed:.1f} s: {line}")


# -- 2. endpoints that cannot be used ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "option", "endpoint"),
    [
        ("onboard", "--listen", "tcp/nonsense:99999"),
        ("ground", "--listen", "tcp/nonsense:99999"),
        ("ground", "--connect", "tcp/127.0.0.1"),
        ("onboard", "--connect", "foo/bar"),
        ("operator", "--connect", "tcp/127.0.0.1"),
    ],
)
def test_unparsable_endpoint_is_one_line_and_exit_2(command: str, option: str, endpoint: str) -> None:
    extra = ["--http", f"{LOOPBACK}:{free_port()}"] if command == "operator" else []
    out = run_teleview(command, option, endpoint, *extra, timeout=FAIL_TIMEOUT_S)
    assert_clean_failure(out, endpoint)


# -- 3. a Zenoh listen port in use -------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["onboard", "ground"])
def test_zenoh_listen_port_in_use_is_one_line_and_exit_2(command: str) -> None:
    with taken_port() as port:
        out = run_teleview(command, "--listen", f"tcp/{LOOPBACK}:{port}", timeout=FAIL_TIMEOUT_S)
    line = assert_clean_failure(out, f"tcp/{LOOPBACK}:{port}")
    assert "in use" in line


# -- 4. a peer that is not there (yet) ---------------------------------------------------------------------
def ground_health(probe: Probe, predicate: str, timeout: float) -> messages.Health:
    """The first ground health message whose peers section satisfies ``predicate`` (``waiting``,
    ``reached``)."""
    key = keys.health(V, "ground")

    def newest() -> messages.Health | None:
        samples = probe.samples[key]  # called with the probe's lock held (wait_until)
        if not samples:
            return None
        health = messages.decode(samples[-1][1], messages.Health)
        waiting = bool(health.peers.get("waiting_for"))
        return health if waiting == (predicate == "waiting") else None

    found: list[messages.Health] = []

    def seen() -> bool:
        health = newest()
        if health is not None:
            found.append(health)
        return health is not None

    probe.wait_until(seen, timeout, f"a ground health message, peer {predicate}")
    return found[-1]


def test_ground_waits_for_its_peer_says_so_and_takes_it_when_it_comes() -> None:
    onboard_port, ground_port = free_port(), free_port()
    endpoint = f"tcp/{LOOPBACK}:{onboard_port}"
    ground = Process(
        ["ground", "--connect", endpoint, "--listen", f"tcp/{LOOPBACK}:{ground_port}", "--size", "320x180"]
    )
    probe = None
    onboard = None
    try:
        ground.wait_for("ground uav1: up", START_S)
        probe = Probe([f"tcp/{LOOPBACK}:{ground_port}"])
        probe.watch(keys.health(V, "ground"))
        first = ground.wait_for(f"ground uav1: waiting for a peer at {endpoint}", 15)
        index = ground.lines.index(first.string)
        ground.wait_for(f"ground uav1: waiting for a peer at {endpoint}", 15, after=index + 1)  # again
        health = ground_health(probe, "waiting", 15)
        assert health.peers["waiting_for"] == endpoint and health.peers["reached"] == 0
        assert float(health.peers["waiting_s"]) > 0
        assert ground.proc.poll() is None  # a peer not up yet is no reason to exit

        onboard = Process(["onboard", "--listen", endpoint])
        ground.wait_for(f"ground uav1: reached the peer at {endpoint}", START_S)
        health = ground_health(probe, "reached", 15)
        assert health.peers["reached"] == 1 and health.peers["connected"] >= 1
        reached = [line for line in ground.lines if "reached the peer" in line]
        assert len(reached) == 1, reached  # said once
    finally:
        if probe is not None:
            probe.close()
        codes = {"ground": ground.stop(30), "onboard": onboard.stop(30) if onboard is not None else 0}
        assert codes == {"ground": 0, "onboard": 0}, codes


# -- 5. Ctrl-C stops any service within a second -----------------------------------------------------------
def test_netem_proxy_stops_at_the_first_ctrl_c() -> None:
    listen, upstream = free_port(), free_port()
    proxy = Process(
        ["netem", "proxy", "--link", f"radio={LOOPBACK}:{listen},{LOOPBACK}:{upstream}", "--profile", "lte"]
    )
    try:
        proxy.wait_for("teleview netem: radio .* each way", START_S)
        elapsed = stop_time(proxy)
    finally:
        proxy.stop()
    print(f"netem proxy stopped {elapsed:.2f} s after Ctrl-C")
    assert elapsed < STOP_BOUND_S


def test_onboard_stops_at_once_while_its_cameras_start() -> None:
    onboard = Process(["onboard", "--listen", f"tcp/{LOOPBACK}:{free_port()}"])
    try:
        onboard.wait_for("onboard uav1: up", START_S)  # the first frames are still being made
        elapsed = stop_time(onboard)
    finally:
        onboard.stop()
    print(f"onboard (starting its cameras) stopped {elapsed:.2f} s after Ctrl-C")
    assert elapsed < STOP_BOUND_S


class Viewer:
    """A page's WebSocket to the operator, on a thread of its own; ``frame`` is set at the first JPEG."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.frame = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()

    async def _run(self) -> None:
        async with aiohttp.ClientSession() as session, session.ws_connect(self.url) as ws:
            async for msg in ws:
                if msg.type == aiohttp.WSMsgType.BINARY:
                    self.frame.set()


def test_operator_ground_and_onboard_stop_at_once_while_they_work() -> None:
    """The chain a user runs, composites reaching a page: each stopped in turn, each within the bound."""
    onboard_port, ground_port, http = free_port(), free_port(), free_port()
    onboard_ep, ground_ep = f"tcp/{LOOPBACK}:{onboard_port}", f"tcp/{LOOPBACK}:{ground_port}"
    onboard = Process(["onboard", "--listen", onboard_ep])
    ground = Process(["ground", "--connect", onboard_ep, "--listen", ground_ep, "--size", "320x180"])
    operator = Process(
        ["operator", "--connect", ground_ep, "--connect", onboard_ep, "--http", f"{LOOPBACK}:{http}"]
    )
    times: dict[str, float] = {}
    try:
        onboard.wait_for("onboard uav1: up", START_S)
        ground.wait_for("ground uav1: up", START_S)
        operator.wait_for("operator uav1: up", START_S)
        viewer = Viewer(operator.page_url().replace("/?", "/ws?"))
        assert viewer.frame.wait(START_S), "no composite reached the page"
        for name, proc in (("operator", operator), ("ground", ground), ("onboard", onboard)):
            times[name] = stop_time(proc)
        viewer.thread.join(10)
    finally:
        for proc in (operator, ground, onboard):
            proc.stop()
    print("stopped after Ctrl-C: " + ", ".join(f"{name} {t:.2f} s" for name, t in times.items()))
    assert all(t < STOP_BOUND_S for t in times.values()), times


# -- 6. a demo whose child cannot start --------------------------------------------------------------------
@pytest.mark.parametrize("taken", ["http", "zenoh"])
def test_demo_whose_child_cannot_start_stops_the_others_and_exits_2(taken: str) -> None:
    zenoh, gimbal = free_ports(3), free_port(socket.SOCK_DGRAM)
    with taken_port() as port:
        http = port if taken == "http" else free_port()
        if taken == "zenoh":
            zenoh = port  # the onboard service's: the first of the demo's Zenoh ports
        out = run_teleview(
            "demo",
            *("--http", f"{LOOPBACK}:{http}", "--zenoh-port", str(zenoh), "--gimbal-port", str(gimbal)),
            timeout=120,
        )
        # What the demo started is gone: the ports its services held are free again.
        others = [] if taken == "zenoh" else [zenoh, zenoh + 1]
        assert all(bindable(p) for p in others), others
        assert bindable(gimbal, socket.SOCK_DGRAM)
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert "open http" not in out.stdout, out.stdout
    assert "Traceback" not in out.stderr, out.stderr
    failed = "operator" if taken == "http" else "onboard"
    named = f"{LOOPBACK}:{port}" if taken == "http" else f"tcp/{LOOPBACK}:{port}"
    assert any("error" in line and named in line for line in out.stderr.splitlines()), out.stderr
    assert f"teleview demo: {failed} exited with status 2; stopping the others" in out.stderr


# -- 7. a demo killed outright ------------------------------------------------------------------------------
def children_of(pid: int) -> list[int]:
    return [
        int(child)
        for task in Path(f"/proc/{pid}/task").iterdir()
        for child in (task / "children").read_text().split()
    ]


def wait_gone(pids: list[int], timeout: float) -> list[int]:
    """Wait until every process in ``pids`` has exited (pidfds become readable); those still running."""
    fds = {}
    for pid in pids:
        try:
            fds[os.pidfd_open(pid)] = pid
        except ProcessLookupError:
            continue  # gone already
    deadline = time.monotonic() + timeout
    try:
        while fds:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            readable, _, _ = select.select(list(fds), [], [], remaining)
            for fd in readable:
                os.close(fd)
                del fds[fd]
        return sorted(fds.values())
    finally:
        for fd in fds:
            os.close(fd)


def _token_folders() -> set[Path]:
    """The demo's token folders in this host's temporary directory."""
    return set(Path(tempfile.gettempdir()).glob("teleview-demo-*"))


def test_killed_demo_leaves_no_orphans() -> None:
    before = _token_folders()
    demo = Process(
        [
            "demo",
            *("--http", f"{LOOPBACK}:{free_port()}", "--zenoh-port", str(free_ports(3))),
            *("--gimbal-port", str(free_port(socket.SOCK_DGRAM))),
        ]
    )
    try:
        for line in ("sim-gimbal: listening", "onboard uav1: up", "ground uav1: up", "operator uav1: up"):
            demo.wait_for(line, START_S)
        children = children_of(demo.proc.pid)
        assert len(children) == 4, children
        # The operator has read its tokens: the demo removes their files once all are up (no event tells
        # the test when; a bounded look every 50 ms), so a SIGKILL leaves no secret on disk.
        deadline = time.monotonic() + 10
        while _token_folders() - before and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(demo.proc.pid, signal.SIGKILL)  # the demo only: its children are in sessions of their own
        assert demo.proc.wait(10) == -signal.SIGKILL
        started = time.monotonic()
        left = wait_gone(children, 30)
        elapsed = time.monotonic() - started
        assert not left, f"still running after the demo was killed: {left}"
        assert not _token_folders() - before, "the killed demo left its token files"
    finally:
        demo.stop()
    print(f"the demo's {len(children)} children were gone {elapsed:.2f} s after it was killed")
    for line in ("onboard uav1: stopped", "ground uav1: stopped", "sim-gimbal: stopped"):
        assert any(line in seen for seen in demo.lines), line
    assert sum("parent process is gone" in seen for seen in demo.lines) == 4
