"""The operator's WebSocket is newest-wins: a page that paints slower than composites come is sent at
most ``MAX_IN_FLIGHT`` frames it has not yet reported painted, and then the newest one, never a queue."""

from __future__ import annotations

import asyncio
import json
import time

import aiohttp

from teleview.common import keys, messages
from teleview.common.session import FRAMES, open_session, publisher
from teleview.harness.processes import LOOPBACK, free_port
from teleview.operator.server import OperatorServer
from teleview.operator.viewer import MAX_IN_FLIGHT

KEY = "teleview/uav1/view/composite"
TOKENS = {"pilot": "pilot-token-of-the-test", "viewer": "viewer-token-of-the-test"}


def _header(seq: int) -> bytes:
    now = time.time_ns()
    return messages.encode(
        messages.CompositeHeader(
            seq=seq,
            view="composite",
            mode="predictive",
            display_ns=now,
            publish_ns=now,
            ptz_capture_ns=now,
            content_age_s=0.0,
            rotation_deg=0.0,
            ptz_fraction=1.0,
            omni_fraction=0.0,
            empty_fraction=0.0,
            predicting=True,
            width=16,
            height=16,
        )
    )


async def _frames(ws: aiohttp.ClientWebSocketResponse, quiet_s: float) -> list[int]:
    """The seqs of the frames that arrive until none has for ``quiet_s``."""
    seqs = []
    while True:
        try:
            msg = await ws.receive(timeout=quiet_s)
        except TimeoutError:
            return seqs
        if msg.type == aiohttp.WSMsgType.TEXT and json.loads(msg.data)["type"] == "frame":
            seqs.append(json.loads(msg.data)["seq"])


async def _scenario() -> None:
    zenoh_port, http = free_port(), free_port()
    session = open_session(listen=[f"tcp/{LOOPBACK}:{zenoh_port}"])
    pub = publisher(session, KEY, FRAMES)
    server = OperatorServer(
        vehicle="uav1", connect=[f"tcp/{LOOPBACK}:{zenoh_port}"], port=http, tokens=TOKENS
    )
    await server.start()
    try:
        async with (
            aiohttp.ClientSession() as client,
            client.ws_connect(f"http://{LOOPBACK}:{http}/ws?token={TOKENS['pilot']}") as ws,
        ):
            assert json.loads((await ws.receive(timeout=10)).data)["type"] == "hello"
            seq = 0
            first: list[int] = []
            deadline = time.monotonic() + 30
            while not first:  # until the operator's subscription has met our publisher
                assert time.monotonic() < deadline, "no frame reached the page"
                seq += 1
                pub.put(b"\xff\xd8jpeg", attachment=_header(seq))
                first = await _frames(ws, 0.2)
            for _ in range(30):  # a burst the page does not report painted
                seq += 1
                pub.put(b"\xff\xd8jpeg", attachment=_header(seq))
            held = first + await _frames(ws, 1.0)
            assert len(held) <= MAX_IN_FLIGHT, held  # nothing queued for a page that has not painted
            for s in held:
                await ws.send_str(json.dumps({"type": "painted", "seq": s}))
            after = await _frames(ws, 1.0)
            got = held + after
            # Then the newest, and only it (unless it already went out as the second in flight).
            assert got[-1] == seq and len(after) <= 1 and len(set(got)) == len(got), (held, after, seq)
    finally:
        await server.close()
        session.close()


def test_a_slow_page_gets_the_newest_frame_not_a_queue() -> None:
    asyncio.run(_scenario())


async def _full_stick(full_stick_deg_s: float) -> list[messages.GimbalCommand]:
    zenoh_port, http = free_port(), free_port()
    session = open_session(listen=[f"tcp/{LOOPBACK}:{zenoh_port}"])
    got: list[messages.GimbalCommand] = []
    sub = session.declare_subscriber(
        keys.gimbal_cmd("uav1"),
        lambda s: got.append(messages.decode(s.payload.to_bytes(), messages.GimbalCommand)),
    )
    server = OperatorServer(
        vehicle="uav1",
        connect=[f"tcp/{LOOPBACK}:{zenoh_port}"],
        port=http,
        full_stick_deg_s=full_stick_deg_s,
        tokens=TOKENS,
    )
    await server.start()
    try:
        async with (
            aiohttp.ClientSession() as client,
            client.ws_connect(f"http://{LOOPBACK}:{http}/ws?token={TOKENS['pilot']}") as ws,
        ):
            assert json.loads((await ws.receive(timeout=10)).data)["type"] == "hello"
            deadline = time.monotonic() + 30
            while not got:  # until the operator's publisher has met our subscriber
                assert time.monotonic() < deadline, "no command reached the vehicle's key"
                await ws.send_str(json.dumps({"type": "input", "yaw": 1.0, "pitch": -1.0}))
                await asyncio.sleep(0.1)  # the page sends input at 10 Hz; resent until one arrives
    finally:
        await server.close()
        sub.undeclare()
        session.close()
    return got


def test_a_full_stick_commands_the_rigs_full_stick_rate() -> None:
    """The rate comes from the rig's ``operator.full_stick_deg_s``, not a constant of the page's."""
    for rate in (30.0, 90.0):
        commands = asyncio.run(_full_stick(rate))
        assert all(c.mode == "rate" for c in commands)
        assert (commands[0].yaw, commands[0].pitch) == (rate, -rate), (rate, commands[0])
