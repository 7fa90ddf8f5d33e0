"""The operator page tried as an attacker would, over real HTTP and WebSockets and a real Zenoh session
that stands for the vehicle: no token, a wrong one, a forged ``Host``, a viewer's token that tries to
steer, a message of 1 MiB, a flood of inputs, a malformed message, one page too many. Each refusal is
counted in the operator's health; what reaches the vehicle is what the limits allow."""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path

import aiohttp
import pytest
import zenoh

from teleview.common import keys, messages
from teleview.common.session import open_session
from teleview.harness.processes import LOOPBACK, free_port, run_teleview
from teleview.operator.page_limits import MAX_CONNECTIONS, MAX_INPUTS_PER_S
from teleview.operator.server import OperatorServer

V = "uav1"
TOKENS = {"pilot": "pilot-token-of-the-test", "viewer": "viewer-token-of-the-test"}


@dataclass
class Vehicle:
    """What the vehicle's side hears: each gimbal command with its arrival time, the operator's health."""

    commands: list[tuple[float, messages.GimbalCommand]] = field(default_factory=list)
    health: list[messages.Health] = field(default_factory=list)
    heard: threading.Condition = field(default_factory=threading.Condition)

    def on_command(self, sample: zenoh.Sample) -> None:
        self.commands.append(
            (time.monotonic(), messages.decode(sample.payload.to_bytes(), messages.GimbalCommand))
        )

    def on_health(self, sample: zenoh.Sample) -> None:
        with self.heard:
            self.health.append(messages.decode(sample.payload.to_bytes(), messages.Health))
            self.heard.notify_all()

    def refused_after(self, since: int) -> dict[str, int]:
        """The refusals in the first health message published after the ``since``-th (one a second)."""
        with self.heard:
            assert self.heard.wait_for(lambda: len(self.health) > since, 10), "no operator health"
            latest = self.health[since].commands
        return {k.removeprefix("refused_"): int(v) for k, v in latest.items() if k.startswith("refused_")}


@dataclass
class Served:
    server: OperatorServer
    http: int
    vehicle: Vehicle

    def url(self, path: str = "/", role: str | None = "pilot") -> str:
        query = "" if role is None else f"?token={TOKENS[role]}"
        return f"http://{LOOPBACK}:{self.http}{path}{query}"

    async def refused(self) -> dict[str, int]:
        """The refusals as the operator's next health message counts them."""
        return await asyncio.to_thread(self.vehicle.refused_after, len(self.vehicle.health))


@contextlib.asynccontextmanager
async def served() -> AsyncIterator[Served]:
    zenoh_port, http = free_port(), free_port()
    session = open_session(listen=[f"tcp/{LOOPBACK}:{zenoh_port}"])
    vehicle = Vehicle()
    subs = [
        session.declare_subscriber(keys.gimbal_cmd(V), vehicle.on_command),
        session.declare_subscriber(keys.health(V, "operator"), vehicle.on_health),
    ]
    server = OperatorServer(vehicle=V, connect=[f"tcp/{LOOPBACK}:{zenoh_port}"], port=http, tokens=TOKENS)
    await server.start()
    try:
        yield Served(server, http, vehicle)
    finally:
        await server.close()
        for sub in subs:
            sub.undeclare()
        session.close()


async def _hello(ws: aiohttp.ClientWebSocketResponse) -> dict[str, object]:
    hello = json.loads((await ws.receive(timeout=10)).data)
    assert hello["type"] == "hello", hello
    return dict(hello)


async def _answer(ws: aiohttp.ClientWebSocketResponse, kind: str) -> dict[str, object]:
    """The next message of ``kind`` (frames and the like skipped)."""
    while True:
        msg = await ws.receive(timeout=10)
        assert msg.type == aiohttp.WSMsgType.TEXT, msg
        data = json.loads(msg.data)
        if data["type"] == kind:
            return dict(data)


async def _until_a_command_arrives(s: Served, ws: aiohttp.ClientWebSocketResponse) -> None:
    deadline = time.monotonic() + 30
    while not s.vehicle.commands:  # until the operator's publisher has met the vehicle's subscriber
        assert time.monotonic() < deadline, "no command reached the vehicle"
        await ws.send_str(json.dumps({"type": "input", "yaw": 0.5, "pitch": 0.0}))
        await asyncio.sleep(0.1)


def test_no_token_or_a_wrong_one_gets_401_and_the_token_becomes_a_strict_http_only_cookie() -> None:
    async def scenario() -> None:
        async with served() as s, aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client:
            for url in (s.url(role=None), s.url("/ws", role=None), s.url().replace("pilot-token", "guess")):
                async with client.get(url, allow_redirects=False) as r:
                    assert r.status == 401, (url, r.status)
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await client.ws_connect(s.url("/ws", role=None))
            assert refused.value.status == 401
            async with client.get(s.url(), allow_redirects=False) as r:  # the printed URL
                assert r.status == 303 and r.headers["Location"] == "/", (r.status, r.headers)
                cookie = r.headers["Set-Cookie"]
            assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and "Path=/" in cookie, cookie
            assert TOKENS["pilot"] not in cookie  # the cookie is not the token
            async with client.get(s.url(role=None)) as r:  # the cookie alone, as the page's reload
                assert r.status == 200 and "<canvas" in await r.text()
            async with client.ws_connect(s.url("/ws", role=None)) as ws:  # the page's socket, by cookie
                assert (await _hello(ws))["role"] == "pilot"
            assert (await s.refused())["unauthorized"] == 4

    asyncio.run(scenario())


def test_the_pages_scripts_need_the_cookie_and_nothing_else_in_the_package_is_served() -> None:
    async def scenario() -> None:
        async with served() as s, aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client:
            async with client.get(s.url("/static/page.js", role=None)) as r:
                assert r.status == 401, r.status
            async with client.get(s.url(), allow_redirects=False) as r:  # the cookie, as the page gets it
                assert r.status == 303
            async with client.get(s.url("/static/page.js", role=None)) as r:
                assert r.status == 200 and r.content_type == "text/javascript", (r.status, r.content_type)
                assert "new WebSocket" in await r.text()
            for name in ("server.py", "index.html", "..%2Fserver.py", "%2E%2E%2Fpage_access.py"):
                async with client.get(s.url(f"/static/{name}", role=None)) as r:
                    assert r.status == 404, (name, r.status)

    asyncio.run(scenario())


def test_a_forged_host_gets_403_even_with_the_token() -> None:
    """DNS rebinding: a name of the attacker's that resolves to 127.0.0.1 reaches the page as its Host."""

    async def scenario() -> None:
        async with served() as s, aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client:
            for host in (f"evil.example:{s.http}", "evil.example", f"127.0.0.1:{s.http + 1}"):
                async with client.get(s.url(), headers={"Host": host}, allow_redirects=False) as r:
                    assert r.status == 403, (host, r.status)
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await client.ws_connect(s.url("/ws"), headers={"Host": f"evil.example:{s.http}"})
            assert refused.value.status == 403
            for host in (f"127.0.0.1:{s.http}", f"localhost:{s.http}"):  # what a browser here sends
                async with client.get(s.url(), headers={"Host": host}) as r:
                    assert r.status == 200, (host, r.status)
            assert (await s.refused())["host"] == 4

    asyncio.run(scenario())


def test_a_socket_opened_by_a_page_of_another_origin_gets_403() -> None:
    """The cookie rides along (another port of this host is the same site): the Origin refuses it."""

    async def scenario() -> None:
        async with served() as s, aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client:
            await client.get(s.url())  # the cookie, as the operator's browser holds it
            for origin in (f"http://127.0.0.1:{s.http + 1}", "http://evil.example", "null"):
                with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                    await client.ws_connect(s.url("/ws", role=None), origin=origin)
                assert refused.value.status == 403, origin
            async with client.ws_connect(s.url("/ws", role=None), origin=f"http://127.0.0.1:{s.http}") as ws:
                await _hello(ws)  # the page's own origin
            assert (await s.refused())["origin"] == 3

    asyncio.run(scenario())


def test_a_viewer_cannot_steer_zoom_or_take_control() -> None:
    async def scenario() -> None:
        async with served() as s, aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client:
            async with client.ws_connect(s.url("/ws", role="viewer")) as ws:
                assert (await _hello(ws))["role"] == "viewer"
                for msg in (
                    {"type": "input", "yaw": 1.0, "pitch": 0.0},
                    {"type": "input", "yaw": 0.0, "pitch": 0.0, "zoom": 1},
                    {"type": "release"},
                    {"type": "study-start", "task": "tracking"},
                ):
                    await ws.send_str(json.dumps(msg))
                    answer = await _answer(ws, "error")
                    assert "viewer" in str(answer["error"]), answer
                await ws.send_str(json.dumps({"type": "mode", "predicting": False}))  # watching is allowed
                refused = await s.refused()
            assert refused["viewer"] == 4 and s.server.controller is None
            assert not s.vehicle.commands, s.vehicle.commands  # nothing reached the vehicle
            async with client.ws_connect(s.url("/ws", role="pilot")) as pilot:  # the pilot still steers
                await _hello(pilot)
                await _until_a_command_arrives(s, pilot)
                assert str(s.server.controller).startswith("pilot-")

    asyncio.run(scenario())


def test_a_flood_and_a_1_mib_message_are_refused_and_the_pilot_keeps_control() -> None:
    async def scenario() -> None:
        async with served() as s, aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client:
            async with client.ws_connect(s.url("/ws")) as pilot:
                me = (await _hello(pilot))["name"]
                await _until_a_command_arrives(s, pilot)  # at half a stick: the flood's are full
                for _ in range(1000):
                    await pilot.send_str(json.dumps({"type": "input", "yaw": 1.0, "pitch": 0.0}))
                async with client.ws_connect(s.url("/ws")) as other:  # a second page of the pilot's
                    await _hello(other)
                    await other.send_str("x" * (1 << 20))
                    closed = await other.receive(timeout=10)
                    assert closed.type == aiohttp.WSMsgType.CLOSE and closed.data == 1009, closed
                await pilot.send_str(json.dumps({"type": "painted", "seq": 1}))  # the socket is still up
                refused = await s.refused()
                assert s.server.controller == me
            arrived = sorted(
                t for t, cmd in s.vehicle.commands if cmd.yaw == s.server.messages.full_stick_deg_s
            )
            densest = max(sum(1 for u in arrived if t <= u < t + 1.0) for t in arrived)
            print(f"1,000 inputs: {len(arrived)} commands reached the vehicle, at most {densest} in one "
                  f"second; refused {refused}")  # fmt: skip
            assert 0 < len(arrived) <= MAX_INPUTS_PER_S and densest <= MAX_INPUTS_PER_S, len(arrived)
            assert refused["input_rate"] == 1000 - len(arrived) and refused["oversize"] == 1, refused

    asyncio.run(scenario())


def test_a_malformed_message_is_answered_and_counted_and_the_socket_stays_up() -> None:
    async def scenario() -> None:
        async with (
            served() as s,
            aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client,
            client.ws_connect(s.url("/ws")) as ws,
        ):
            await _hello(ws)
            bad = [
                "not json",
                json.dumps([1, 2]),
                json.dumps({"type": "input", "yaw": "left"}),
                json.dumps({"type": "input", "yaw": 1e308 * 10}),  # infinity, as JSON spells it
                json.dumps({"type": "input", "yaw": 7}),
                json.dumps({"type": "painted", "seq": {"a": 1}}),
                json.dumps({"type": "vehicle", "vehicle": None}),
                json.dumps({"type": "mode", "predicting": "yes"}),
            ]
            for text in bad:
                await ws.send_str(text)
                assert str((await _answer(ws, "error"))["error"]).startswith("malformed"), text
            await ws.send_bytes(b"\x00\x01")
            assert str((await _answer(ws, "error"))["error"]).startswith("malformed")
            assert not s.vehicle.commands
            await _until_a_command_arrives(s, ws)  # still up, and still steering
            assert (await s.refused())["malformed"] == len(bad) + 1

    asyncio.run(scenario())


def test_one_page_more_than_the_limit_is_refused() -> None:
    async def scenario() -> None:
        async with (
            served() as s,
            aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as client,
            contextlib.AsyncExitStack() as pages,
        ):
            for _ in range(MAX_CONNECTIONS):
                await _hello(await pages.enter_async_context(client.ws_connect(s.url("/ws", role="viewer"))))
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await client.ws_connect(s.url("/ws", role="viewer"))
            assert refused.value.status == 503
            assert (await s.refused())["connections"] == 1

    asyncio.run(scenario())


def test_token_and_tls_files_that_cannot_be_used_are_named(tmp_path: Path) -> None:
    short = tmp_path / "short"
    short.write_text("abc\n")
    same = tmp_path / "same"
    same.write_text("a-token-long-enough-for-both\n")
    cases = {
        f"pilot={tmp_path}/missing": f"operator.tokens.pilot: cannot read {tmp_path}/missing",
        f"viewer={short}": f"operator.tokens.viewer: {short} must hold one token of at least 16 characters",
        f"pilot={same},viewer={same}": "the pilot's and the viewer's tokens must differ",
        "pilot": "--tokens takes pilot=FILE,viewer=FILE, got 'pilot'",
        "driver=x": "--tokens takes pilot=FILE,viewer=FILE, got 'driver=x'",
    }
    for tokens, named in cases.items():
        done = run_teleview("operator", "--tokens", tokens, "--http", f"{LOOPBACK}:{free_port()}")
        assert done.returncode == 2 and named in done.stderr, (tokens, done.returncode, done.stderr)
    done = run_teleview(
        "operator", "--tls", f"cert={short},key={short}", "--http", f"{LOOPBACK}:{free_port()}"
    )
    assert done.returncode == 2 and f"operator.tls: cannot use {short} with {short}" in done.stderr, (
        done.stderr
    )
    done = run_teleview("operator", "--tls", f"cert={short}")
    assert done.returncode == 2 and "--tls takes cert=FILE,key=FILE" in done.stderr, done.stderr
