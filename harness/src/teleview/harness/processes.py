"""Helpers that tests share: free loopback ports, real processes started and stopped as a user would.

Processes start in their own session and are stopped with SIGINT to the group; their output is read
on a thread so a test can wait for a line (an event with a timeout, never a sleep).
"""

from __future__ import annotations

import contextlib
import os
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:
    from teleview.common.netem import Link, Profile, ToxiproxyServer

LOOPBACK = "127.0.0.1"


#: Where free ports are looked for: below the kernel's ephemeral range, which outgoing connections take
#: their source ports from. A port from that range can be taken by a dial to it before the service that
#: is to listen there is up (a TCP connection to itself, on loopback), and the service then cannot bind.
PORTS = range(20000, 32768)


def ephemeral_ports() -> range:
    """The kernel's range of source ports for outgoing connections."""
    try:
        low, high = (int(v) for v in Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
    except (OSError, ValueError):
        return range(32768, 61000)
    return range(low, high + 1)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 outside the ephemeral range that was free a moment ago (TCP by default,
    ``socket.SOCK_DGRAM`` for UDP)."""
    ephemeral = ephemeral_ports()
    candidates = [p for p in PORTS if p not in ephemeral]
    for port in random.sample(candidates, k=min(200, len(candidates))):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind((LOOPBACK, port))
            except OSError:
                continue
            return port
    raise OSError(f"no free port on {LOOPBACK} among {len(candidates)} outside the ephemeral range")


def free_ports(count: int) -> int:
    """The first of ``count`` consecutive TCP ports on 127.0.0.1 that were free a moment ago (the demo
    takes its Zenoh ports in a row)."""
    while True:
        first = free_port()
        with contextlib.ExitStack() as held:
            try:
                for port in range(first, first + count):
                    held.enter_context(socket.socket()).bind((LOOPBACK, port))
            except OSError:
                continue
        return first


def run_teleview(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """A ``teleview`` subcommand run to its end as a real process: exit status, stdout and stderr."""
    return subprocess.run(
        [sys.executable, "-m", "teleview.common.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        check=False,
    )


class Process:
    """A ``teleview`` subcommand as a real process, its stderr collected line by line."""

    running: ClassVar[set[Process]] = set()

    @classmethod
    def stop_all(cls) -> None:
        """Stop whatever a failed test left running."""
        for proc in list(cls.running):
            proc.stop(5.0)

    def __init__(
        self, args: Sequence[str], *, env: dict[str, str] | None = None, prefix: Sequence[str] = ()
    ) -> None:
        """``prefix``: what runs it (``ip netns exec NS``: on another host of a two-host test)."""
        self.command = list(args)
        self.args = [*prefix, sys.executable, "-m", "teleview.common.cli", *args]
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(
            self.args,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1", **(env or {})},
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        Process.running.add(self)

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float, *, after: int = 0) -> re.Match[str]:
        """The first stderr line from index ``after`` on matching ``pattern``; AssertionError on timeout."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self.lines[after:]:
                    match = regex.search(line)
                    if match:
                        return match
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    tail = "\n".join(self.lines[-20:])
                    raise AssertionError(
                        f"no line matching {pattern!r} within {timeout} s; last output:\n{tail}"
                    )
                self._cond.wait(remaining)

    def page_url(self, role: str = "pilot", timeout: float = 120.0) -> str:
        """The operator page's URL for ``role``, token and all, as ``teleview operator`` (alone, or in
        the demo) printed it."""
        return self.wait_for(rf"operator \S+: {role} (https?://\S+)", timeout).group(1)

    def tail(self, n: int = 30) -> str:
        """The last ``n`` lines it wrote, for a failure's message."""
        with self._cond:
            return "\n".join(self.lines[-n:])

    def wait(self, timeout: float) -> int:
        """The exit code of a process that ends by itself (AssertionError if it is still running)."""
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.command} still running after {timeout} s") from None
        self._reader.join(5)
        Process.running.discard(self)
        return int(code)

    def stop(self, timeout: float = 15.0) -> int:
        """SIGINT to the process group, then the exit code (SIGKILL if it does not stop in time)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:  # hung: dump every thread's stack (faulthandler), then kill
                os.killpg(self.proc.pid, signal.SIGABRT)
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                    self.proc.wait(5)
        self._reader.join(5)
        Process.running.discard(self)
        return int(self.proc.returncode)


class Probe:
    """A Zenoh session of the test's own that records what arrives on some keys, with arrival times."""

    def __init__(
        self,
        connect: Sequence[str] = (),
        *,
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
        mode: str = "peer",
    ) -> None:
        from teleview.common.session import open_session  # noqa: PLC0415 - keep this module import-light

        self.session = open_session(connect=connect, listen=listen, zenoh_config=zenoh_config, mode=mode)
        self.samples: dict[str, list[tuple[float, bytes, bytes | None]]] = {}
        self._cond = threading.Condition()
        self._subs: list[object] = []

    def watch(self, key: str) -> None:
        self.samples.setdefault(key, [])

        def on_sample(sample: object) -> None:
            payload = sample.payload.to_bytes()  # type: ignore[attr-defined]
            attachment = sample.attachment  # type: ignore[attr-defined]
            with self._cond:
                self.samples[key].append(
                    (time.monotonic(), payload, None if attachment is None else attachment.to_bytes())
                )
                self._cond.notify_all()

        self._subs.append(self.session.declare_subscriber(key, on_sample))

    def count(self, key: str) -> int:
        with self._cond:
            return len(self.samples[key])

    def wait_count(self, key: str, n: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while len(self.samples[key]) < n:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AssertionError(
                        f"{key}: {len(self.samples[key])} samples, expected {n} within {timeout} s"
                    )
                self._cond.wait(remaining)

    def since(self, key: str, t: float) -> list[tuple[float, bytes, bytes | None]]:
        with self._cond:
            return [s for s in self.samples[key] if s[0] >= t]

    def forget(self, before: float) -> None:
        """Drop what arrived before ``before`` (monotonic): a long measurement keeps only what it needs."""
        with self._cond:
            for samples in self.samples.values():
                samples[:] = [s for s in samples if s[0] >= before]

    def put(self, key: str, payload: bytes, *, attachment: bytes | None = None) -> None:
        """Publish as a command is published: blocking rather than dropping under congestion."""
        from teleview.common.session import COMMANDS  # noqa: PLC0415

        self.session.put(
            key,
            payload,
            priority=COMMANDS.priority,
            congestion_control=COMMANDS.congestion_control,
            express=True,
            attachment=attachment,
        )

    def close(self) -> None:
        """Undeclare and close (again: nothing)."""
        subs, self._subs = self._subs, []
        for sub in subs:
            sub.undeclare()  # type: ignore[attr-defined]
        if not self.session.is_closed():
            self.session.close()

    def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> float:
        """Wait for ``predicate`` (checked at each arrival); the monotonic time it became true."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
                self._cond.wait(remaining)
            return time.monotonic()


def parent_pid(pid: int) -> int:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return 0
    return int(stat[stat.rindex(")") + 2 :].split()[1])


def descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (children, their children, ...), as /proc lists them now."""
    found: list[int] = []
    todo = [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                children = [int(c) for c in task.joinpath("children").read_text().split()]
            except OSError:
                continue  # the thread or process ended meanwhile
            found += children
            todo += children
    return found


def toxiproxy_server() -> Iterator[ToxiproxyServer]:
    """A pytest fixture body: a Toxiproxy of the test's own on loopback, stopped afterwards.

    Use it as ``toxiproxy = pytest.fixture(scope="module")(testing.toxiproxy_server)`` in a conftest.
    """
    from teleview.common.netem import ToxiproxyServer  # noqa: PLC0415 - keep this module import-light

    server = ToxiproxyServer(LOOPBACK).start()
    try:
        yield server
    finally:
        server.stop()


def proxied_link(server: ToxiproxyServer, name: str, upstream_port: int) -> Link:
    """A proxy ``name`` on a free loopback port in front of ``upstream_port``: connect to ``.endpoint``."""
    return server.api.link(name, f"{LOOPBACK}:{free_port()}", f"{LOOPBACK}:{upstream_port}")


@dataclass
class LinkedServices:
    """``teleview onboard`` and ``teleview ground`` as processes, the ground reaching the onboard service
    through a Toxiproxy link; probes connect to ``onboard_endpoint`` (beside the drone) or
    ``ground_endpoint`` (the ground station's side)."""

    onboard: Process
    ground: Process
    link: Link
    onboard_port: int
    ground_port: int

    @property
    def onboard_endpoint(self) -> str:
        return f"tcp/{LOOPBACK}:{self.onboard_port}"

    @property
    def ground_endpoint(self) -> str:
        return f"tcp/{LOOPBACK}:{self.ground_port}"

    def explain(self, failure: AssertionError) -> AssertionError:
        """``failure`` with what both services last wrote."""
        return AssertionError(
            f"{failure}\n--- onboard:\n{self.onboard.tail()}\n--- ground:\n{self.ground.tail()}"
        )


@contextlib.contextmanager
def onboard_and_ground(
    server: ToxiproxyServer,
    name: str,
    profile: Profile | None = None,
    *,
    onboard_args: Sequence[str] = (),
    ground_size: str = "320x180",
    ground_args: Sequence[str] = (),
) -> Iterator[LinkedServices]:
    """Start both with ``profile`` on the link between them, wait until both are up, and stop both
    (each must exit cleanly) when the block ends."""
    onboard_port, ground_port = free_port(), free_port()
    onboard = Process(["onboard", "--listen", f"tcp/{LOOPBACK}:{onboard_port}", *onboard_args])
    link = proxied_link(server, name, onboard_port)
    if profile is not None:
        link.apply(profile)
    ground_endpoint = f"tcp/{LOOPBACK}:{ground_port}"
    ground = Process(
        [
            "ground",
            "--connect",
            link.endpoint,
            "--listen",
            ground_endpoint,
            "--size",
            ground_size,
            *ground_args,
        ]
    )
    try:
        onboard.wait_for("onboard uav1: up", 60)
        ground.wait_for("ground uav1: up", 60)
        yield LinkedServices(onboard, ground, link, onboard_port, ground_port)
    finally:
        codes = {"ground": ground.stop(30), "onboard": onboard.stop(30)}  # both stopped before judging
        assert codes == {"ground": 0, "onboard": 0}, (
            f"{codes}\n--- onboard:\n{onboard.tail()}\n--- ground:\n{ground.tail()}"
        )
