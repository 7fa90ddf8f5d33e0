"""Hosts for two-host tests: Linux network namespaces the test creates and removes, joined by veth pairs.

:class:`Hosts` makes a drone, a ground station and an intruder, each a namespace with its own loopback,
the drone and the intruder each on a point-to-point link (a veth pair) to the ground. Addresses exist only
inside those namespaces; nothing reaches the machine's own network. A process runs on a host through
``ip netns exec`` (:meth:`Hosts.run`), and a :class:`RemoteProbe` is a Zenoh session on a host that the
test drives over the probe process's stdin and stdout (``python -m teleview.deploy.namespaces``).
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import hashlib
import json
import os
import select
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from teleview.harness.processes import Process

if TYPE_CHECKING:
    from teleview.common.command_auth import CommandSigner

ROLES = ("drone", "ground", "intruder")
ETC_TELEVIEW = "/etc/teleview"
#: The point-to-point links: (host, its address, the ground's address on that link).
LINKS = {"drone": ("10.231.1.1", "10.231.1.2"), "intruder": ("10.231.2.1", "10.231.2.2")}


class NamespaceError(RuntimeError):
    """A namespace or link that could not be made (not root, no ``ip``)."""


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise NamespaceError(f"ip {' '.join(args)}: {done.stderr.strip()}")


def available() -> str | None:
    """Why namespaces cannot be made here, or None when they can."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    return None


@dataclass
class Hosts:
    """The namespaces' names by role (``drone``, ``ground``, ``intruder``)."""

    names: dict[str, str]
    #: A folder each host sees at ``/etc/teleview`` (its own mount namespace binds it there), or None.
    etc: Path | None = None
    #: The user :meth:`run` runs the services as (in the hosts' ``/etc/passwd``); None: root. Needs ``etc``.
    user: str | None = None

    def address(self, role: str) -> str:
        """The host's address on its link to the ground (for ``ground``: its side of the drone's link)."""
        return LINKS["drone"][1] if role == "ground" else LINKS[role][0]

    def ground_address(self, role: str) -> str:
        """The ground's address on the link to ``role``."""
        return LINKS[role][1]

    def prefix(self, role: str, *, user: str | None = None) -> list[str]:
        """What runs a command on host ``role``: as root, or as ``user`` (:meth:`service_user`)."""
        netns = ["ip", "netns", "exec", self.names[role]]
        if self.etc is None:
            return netns
        # A mount namespace of the process's own, in which the test's folder is /etc/teleview: the
        # commands and files of deploy/ run as written, and the machine's own /etc/teleview is untouched.
        bind = 'mount --bind "$0" /etc/teleview && exec "$@"'
        if user is not None:  # ... and, as the service user, the interpreter it needs to run
            bind = f'mount --bind "$0" /etc/teleview && {_reachable_interpreter()}exec setpriv ' + (
                f'--reuid={user} --regid={user} --init-groups -- "$@"'
            )
        return [*netns, "unshare", "--mount", "--propagation", "private", "sh", "-c", bind, str(self.etc)]

    def service_user(self, user: str, uid: int) -> None:
        """``user`` (uid and gid ``uid``) in each host's ``/etc/passwd`` and ``/etc/group`` (``ip netns
        exec`` binds ``/etc/netns/NAME/`` over ``/etc``), and :meth:`run` runs the services as it."""
        for name in self.names.values():
            etc = Path("/etc/netns") / name
            etc.mkdir(parents=True, exist_ok=True)
            passwd = Path("/etc/passwd").read_text()
            etc.joinpath("passwd").write_text(
                f"{passwd}{user}:x:{uid}:{uid}::/nonexistent:/usr/sbin/nologin\n"
            )
            etc.joinpath("group").write_text(f"{Path('/etc/group').read_text()}{user}:x:{uid}:\n")
        self.user = user

    def run(self, role: str, args: Sequence[str], *, env: dict[str, str] | None = None) -> Process:
        """``teleview ARGS`` as a process on host ``role`` (as the service user, once there is one)."""
        return Process(args, env=env, prefix=self.prefix(role, user=self.user))

    def call(
        self, role: str, argv: Sequence[str], *, timeout: float = 60.0, cwd: Path | None = None
    ) -> subprocess.CompletedProcess[str]:
        """A command run to its end on host ``role`` (``teleview`` on its PATH)."""
        path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"
        return subprocess.run(
            [*self.prefix(role), *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            cwd=cwd,
            env={**os.environ, "PATH": path},
        )


def _reachable_interpreter() -> str:
    """Shell that lets any user reach this Python and teleview's code: an overlay (of this mount
    namespace only, its upper layer beside the test's ``/etc/teleview`` folder) over each folder on
    their paths that others may not enter (``/root``, for a Python under ``~/.pyenv``; a clone in a
    0700 temporary folder), with the folder's own mode opened, outermost first; nothing when every
    folder on the way is open. A deployment installs both where its users reach them."""
    needed = [Path(os.path.realpath(sys.executable)), Path(os.path.realpath(__file__))]
    closed = sorted(
        {p for path in needed for p in path.parents if not os.stat(p).st_mode & 0o001},
        key=lambda p: len(p.parts),
    )
    return "".join(
        'top=$(mktemp -d -p "$(dirname "$0")") && mkdir "$top/upper" "$top/work" && '
        'chmod 0755 "$top/upper" && mount -t overlay overlay -o '
        f'lowerdir={folder},upperdir="$top/upper",workdir="$top/work" {folder} && '
        for folder in closed
    )


@contextlib.contextmanager
def etc_mount_point() -> Iterator[None]:
    """``/etc/teleview`` to bind a test's folder on: made (empty) if missing, and removed again after."""
    target = Path(ETC_TELEVIEW)
    made = not target.exists()
    if made:
        target.mkdir(mode=0o755)
    try:
        yield
    finally:
        if made:
            with contextlib.suppress(OSError):  # a mount that outlived its processes keeps it: left empty
                target.rmdir()


@contextlib.contextmanager
def hosts(tag: str | None = None) -> Iterator[Hosts]:
    """Make the three namespaces and their links; remove them (and every link with them) afterwards."""
    why = available()
    if why is not None:
        raise NamespaceError(why)
    tag = tag or str(os.getpid() % 100000)
    names = {role: f"tv{tag}{role[0]}" for role in ROLES}
    made: list[str] = []
    try:
        for name in names.values():
            _ip("netns", "add", name)
            made.append(name)
            _ip("-n", name, "link", "set", "lo", "up")
        for role, (mine, grounds) in LINKS.items():
            here, there = f"tv{tag}{role[0]}0", f"tv{tag}{role[0]}1"
            _ip("link", "add", here, "netns", names[role], "type", "veth", "peer", "name", there, "netns",
                names["ground"])  # fmt: skip
            for ns, dev, address in ((names[role], here, mine), (names["ground"], there, grounds)):
                _ip("-n", ns, "addr", "add", f"{address}/30", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
        yield Hosts(names)
    finally:
        for name in reversed(made):
            with contextlib.suppress(NamespaceError):  # one that failed must not keep the others
                _ip("netns", "del", name)
            shutil.rmtree(Path("/etc/netns") / name, ignore_errors=True)  # a service user's files, if any


class RemoteProbe:
    """A Zenoh session on another host: watches keys, counts and keeps the last sample, puts; driven
    through a probe process (``python -m teleview.deploy.namespaces``) on that host."""

    def __init__(self, hosts_: Hosts, role: str, *, connect: str, zenoh_config: str | None) -> None:
        argv = [
            *hosts_.prefix(role),
            sys.executable,
            "-m",
            "teleview.deploy.namespaces",
            "--connect",
            connect,
        ]
        if zenoh_config:
            argv += ["--zenoh-config", zenoh_config]
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self._lock = threading.Lock()
        self.stderr: list[str] = []
        threading.Thread(target=self._read_stderr, daemon=True).start()
        self.session = bool(self.ask({"op": "ready"}, timeout=60)["session"])

    def _read_stderr(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line.rstrip())

    def ask(self, request: dict[str, Any], timeout: float = 30.0) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        with self._lock:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
            # One answer per request: nothing is read ahead, so the pipe itself says when it is there.
            ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
            if not ready:
                raise AssertionError(
                    f"the probe did not answer {request} within {timeout} s: {self.stderr[-5:]}"
                )
            reply = self.proc.stdout.readline()
        if not reply:
            raise AssertionError(f"the probe ended: {self.stderr[-10:]}")
        answer: dict[str, Any] = json.loads(reply)
        if "error" in answer:
            raise AssertionError(f"probe: {answer['error']}")
        return answer

    def watch(self, key: str) -> None:
        self.ask({"op": "watch", "key": key})

    def count(self, key: str) -> int:
        return int(self.ask({"op": "count", "key": key})["count"])

    def last(self, key: str) -> bytes | None:
        data = self.ask({"op": "last", "key": key})["payload"]
        return None if data is None else base64.b64decode(data)

    def put(self, key: str, payload: bytes, *, signed: bool = False) -> None:
        """``signed``: with the probe's own TLS identity, as an operator's commands are."""
        self.ask({"op": "put", "key": key, "payload": base64.b64encode(payload).decode(), "signed": signed})

    def seen(self, key: str, payload: bytes) -> bool:
        """Whether a sample with exactly ``payload`` came to the watch on ``key``."""
        return bool(
            self.ask({"op": "seen", "key": key, "payload": base64.b64encode(payload).decode()})["seen"]
        )

    def keys(self, key: str) -> list[str]:
        """The keys of the samples that came to the watch on ``key``."""
        return list(self.ask({"op": "keys", "key": key})["keys"])

    def routers(self) -> int:
        return int(self.ask({"op": "routers"})["routers"])

    def wait_count(self, key: str, n: int, timeout: float) -> int:
        """Wait (polling the probe, which answers at once) until ``key`` has ``n`` samples."""
        deadline = time.monotonic() + timeout
        while (got := self.count(key)) < n:
            if time.monotonic() > deadline:
                raise AssertionError(f"{key}: {got} samples, expected {n} within {timeout} s")
            time.sleep(0.1)  # a poll of another process's count, not a synchronisation
        return got

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(AssertionError, OSError):
                self.ask({"op": "close"}, timeout=10)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


class _ProbeSession:
    """The probe process's side: a client session (or none, when no router took it) and what arrived."""

    def __init__(self, session: Any, signer: CommandSigner | None) -> None:
        self.session = session
        self.signer = signer
        self.counts: dict[str, int] = {}
        self.last: dict[str, bytes] = {}
        self.seen: dict[str, set[str]] = {}  # watched key expression -> the keys its samples came on
        self.digests: dict[str, set[bytes]] = {}  # watched key expression -> its payloads' SHA-256
        self.lock = threading.Lock()
        self.subs: list[Any] = []

    def on_sample(self, key: str, sample: Any) -> None:
        with self.lock:
            self.counts[key] += 1
            self.last[key] = sample.payload.to_bytes()
            self.seen.setdefault(key, set()).add(str(sample.key_expr))
            self.digests.setdefault(key, set()).add(hashlib.sha256(self.last[key]).digest())

    def answer(self, op: str, key: str, request: dict[str, Any]) -> dict[str, Any]:
        import zenoh  # noqa: PLC0415 - only the probe process needs it

        if op in ("watch", "count"):
            self.counts.setdefault(key, 0)
        if self.session is None:
            return {"session": False, "count": 0, "payload": None, "routers": 0, "keys": [], "seen": False}
        answer: dict[str, Any] = {"session": True}
        if op == "watch":
            self.subs.append(self.session.declare_subscriber(key, lambda s, k=key: self.on_sample(k, s)))
        elif op == "count":
            with self.lock:
                answer["count"] = self.counts[key]
        elif op == "last":
            with self.lock:
                data = self.last.get(key)
            answer["payload"] = None if data is None else base64.b64encode(data).decode()
        elif op == "put":
            # Not to its own subscribers: what it watches is what others let through to it.
            payload = base64.b64decode(request["payload"])
            signed = request.get("signed") and self.signer is not None
            attachment = self._signature(key, payload) if signed else None
            self.session.put(key, payload, attachment=attachment, allowed_destination=zenoh.Locality.REMOTE)
        elif op == "routers":
            answer["routers"] = len(list(self.session.info.routers_zid()))
        elif op == "keys":
            with self.lock:
                answer["keys"] = sorted(self.seen.get(key, ()))
        elif op == "seen":
            digest = hashlib.sha256(base64.b64decode(request["payload"])).digest()
            with self.lock:
                answer["seen"] = digest in self.digests.get(key, ())
        return answer

    def _signature(self, key: str, payload: bytes) -> bytes | None:
        """Signed for the receiver's clock and boot, as a service's sender signs (its clock reached
        first; one that does not answer within 5 s gets this host's time and no boot)."""
        from teleview.common import keys  # noqa: PLC0415
        from teleview.common.clock import RemoteClock  # noqa: PLC0415

        if self.signer is None:
            return None
        receiver = RemoteClock(keys.clock(key.split("/")[1]))
        receiver.reach(self.session, 5.0)
        return self.signer.attachment(key, payload, receiver=receiver)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        if self.session is not None:
            self.session.close()


def _serve(args: argparse.Namespace) -> int:
    """The probe process: one JSON request per stdin line, one JSON answer per stdout line."""
    import zenoh  # noqa: PLC0415 - only the probe process needs it

    from teleview.common.session import EndpointError, open_session  # noqa: PLC0415

    try:
        session: zenoh.Session | None = open_session(
            connect=[args.connect], zenoh_config=args.zenoh_config, mode="client", router_wait_s=args.wait_s
        )
    except EndpointError as exc:  # no router took it: it has no session, receives and sends nothing
        print(f"probe: {exc}", file=sys.stderr, flush=True)
        session = None
    from teleview.common.command_auth import signer_for  # noqa: PLC0415

    probe = _ProbeSession(session, signer_for(args.zenoh_config))
    for line in sys.stdin:
        request = json.loads(line)
        op, key = request["op"], request.get("key", "")
        try:
            answer = probe.answer(op, key, request)
        except (zenoh.ZError, KeyError) as exc:
            answer = {"error": f"{op} {key}: {exc}"}
        print(json.dumps(answer), flush=True)
        if op == "close":
            break
    probe.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="a Zenoh probe driven over stdin/stdout")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--zenoh-config")
    parser.add_argument("--wait-s", type=float, default=5.0, help="how long to wait for a router")
    return _serve(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
