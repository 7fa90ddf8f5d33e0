"""Injected network latency and faults through Toxiproxy, for latency-injection tests and the users who run
them (``teleview netem``, and the fixtures in :mod:`teleview.harness.processes`).

Toxiproxy is a TCP proxy with an HTTP API: each :class:`Link` is one proxy between a Zenoh ``connect``
endpoint and the ``listen`` endpoint it reaches, and a :class:`Profile` becomes toxics on both directions
(latency with jitter, bandwidth). An outage disables the proxy: open connections are cut and new ones
refused until it is enabled again, as when a radio link drops. Zenoh's explicit endpoints and scouting off
mean nothing goes around the proxy.

The kernel's ``tc netem`` does the same on real Linux hosts; ``deploy/netem/`` has the equivalents.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import threading
import time
import urllib.error
import urllib.request
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

TOXIPROXY_VERSION = "v2.11.0"
TOXIPROXY_ENV = "TELEVIEW_TOXIPROXY"


class NetemError(RuntimeError):
    """Toxiproxy cannot be found, started or told something; the message says what and why."""


@dataclass(frozen=True)
class Profile:
    """One-way latency and jitter (ms) and a bandwidth (bytes/s, 0: unlimited), applied to each direction."""

    name: str
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    rate_bytes_s: int = 0

    def describe(self) -> str:
        rate = f"{self.rate_bytes_s / 1e6:g} MB/s" if self.rate_bytes_s else "unlimited"
        return f"{self.name}: {self.latency_ms:g}±{self.jitter_ms:g} ms each way, {rate}"


PROFILES = {
    p.name: p
    for p in (
        Profile("wifi-good", 20.0, 5.0, 5_000_000),
        Profile("wifi-bad", 80.0, 40.0, 1_000_000),
        Profile("lte", 60.0, 20.0),
        Profile("satcom", 600.0),
        Profile("clean"),
    )
}


def profile(
    name: str,
    *,
    latency_ms: float | None = None,
    jitter_ms: float | None = None,
    rate_bytes_s: int | None = None,
) -> Profile:
    """A named profile (``custom`` starts from nothing), with any value overridden."""
    if name != "custom" and name not in PROFILES:
        raise NetemError(f"unknown profile {name!r}: one of {', '.join([*PROFILES, 'custom'])}")
    base = PROFILES.get(name, Profile("custom"))
    values = {"latency_ms": latency_ms, "jitter_ms": jitter_ms, "rate_bytes_s": rate_bytes_s}
    for key, value in values.items():
        if value is not None and value < 0:
            raise NetemError(f"{key.replace('_', ' ')} must not be negative (got {value})")
    return Profile(
        base.name if all(v is None for v in values.values()) else f"{base.name}+",
        base.latency_ms if latency_ms is None else latency_ms,
        base.jitter_ms if jitter_ms is None else jitter_ms,
        base.rate_bytes_s if rate_bytes_s is None else rate_bytes_s,
    )


def find_server() -> str:
    """The ``toxiproxy-server`` binary: ``$TELEVIEW_TOXIPROXY``, the one ``make`` builds, or on PATH."""
    candidates = [os.environ.get(TOXIPROXY_ENV, "")]
    for parent in Path(__file__).resolve().parents:
        candidates.append(str(parent / ".tools" / "bin" / "toxiproxy-server"))
    candidates.append(shutil.which("toxiproxy-server") or "")
    for path in candidates:
        if path and os.access(path, os.X_OK):
            return path
    raise NetemError(
        "toxiproxy-server not found: run `make toxiproxy` (go install "
        f"github.com/Shopify/toxiproxy/v2/cmd/server@{TOXIPROXY_VERSION}) or set {TOXIPROXY_ENV}"
    )


class Toxiproxy:
    """A client of one Toxiproxy API (``http://HOST:PORT``)."""

    def __init__(self, url: str) -> None:
        self.url = url.rstrip("/")

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(
            self.url + path, data=data, method=method, headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(request, timeout=5) as response:
                text = response.read().decode()
        except urllib.error.HTTPError as exc:
            raise NetemError(f"toxiproxy {method} {path}: {exc.code} {exc.read().decode().strip()}") from exc
        except (urllib.error.URLError, OSError) as exc:
            raise NetemError(f"toxiproxy at {self.url} does not answer: {exc}") from exc
        return json.loads(text) if text.strip().startswith(("{", "[")) else text

    def version(self) -> str:
        return str(self.call("GET", "/version")).strip()

    def link(self, name: str, listen: str, upstream: str) -> Link:
        """A new proxy ``name`` from ``listen`` (HOST:PORT) to ``upstream``, replacing one of that name."""
        proxies = self.call("GET", "/proxies")
        if name in proxies:
            self.call("DELETE", f"/proxies/{name}")
        self.call("POST", "/proxies", {"name": name, "listen": listen, "upstream": upstream, "enabled": True})
        return Link(self, name, listen, upstream)

    def links(self) -> list[Link]:
        return [Link(self, n, p["listen"], p["upstream"]) for n, p in self.call("GET", "/proxies").items()]


@dataclass
class Link:
    """One proxied TCP link; ``endpoint`` is what a Zenoh session connects to instead of the upstream."""

    api: Toxiproxy
    name: str
    listen: str
    upstream: str

    @property
    def endpoint(self) -> str:
        return f"tcp/{self.listen}"

    def apply(self, p: Profile) -> None:
        """Replace this link's toxics by ``p``'s, on both directions."""
        for toxic in self.api.call("GET", f"/proxies/{self.name}/toxics"):
            self.api.call("DELETE", f"/proxies/{self.name}/toxics/{toxic['name']}")
        for stream in ("upstream", "downstream"):
            if p.latency_ms or p.jitter_ms:
                attributes = {"latency": round(p.latency_ms), "jitter": round(p.jitter_ms)}
                self._toxic(f"latency_{stream}", "latency", stream, attributes)
            if p.rate_bytes_s:
                self._toxic(
                    f"bandwidth_{stream}", "bandwidth", stream, {"rate": max(1, p.rate_bytes_s // 1000)}
                )

    def _toxic(self, name: str, kind: str, stream: str, attributes: dict[str, int]) -> None:
        body = {"name": name, "type": kind, "stream": stream, "toxicity": 1.0, "attributes": attributes}
        self.api.call("POST", f"/proxies/{self.name}/toxics", body)

    def set_enabled(self, enabled: bool) -> None:
        """Down (open connections cut, new ones refused) or up again."""
        self.api.call("POST", f"/proxies/{self.name}", {"enabled": enabled})

    def toxics(self) -> list[dict[str, Any]]:
        return list(self.api.call("GET", f"/proxies/{self.name}/toxics"))


class ToxiproxyServer:
    """A ``toxiproxy-server`` process of our own on loopback; a context manager."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, binary: str | None = None) -> None:
        self.binary = binary or find_server()
        self.host = host
        self.port = port or _free_port(host)
        self.api = Toxiproxy(f"http://{host}:{self.port}")
        self.proc: subprocess.Popen[str] | None = None
        self.log: deque[str] = deque(maxlen=200)  # the latest lines, for error messages
        self._serving = threading.Event()

    def start(self, timeout: float = 10.0) -> ToxiproxyServer:
        self.proc = subprocess.Popen(
            [self.binary, "-host", self.host, "-port", str(self.port)],
            stdout=subprocess.PIPE,  # it logs to stdout
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read_log, daemon=True)
        self._reader.start()
        if not self._serving.wait(timeout):
            self.stop()
            raise NetemError(f"{self.binary} did not start its API within {timeout} s: {list(self.log)[-3:]}")
        # It logs just before binding the port: the first call may still be refused, for a moment.
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.api.version()
                return self
            except NetemError:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    self.stop()
                    raise
                time.sleep(0.01)

    def _read_log(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.log.append(line.rstrip())
            if "Starting Toxiproxy HTTP server" in line:
                self._serving.set()
        self._serving.set()  # exited: start() sees it through the API call failing

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self) -> ToxiproxyServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()


def _free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])
