"""The operator's WebSocket is newest-wins: a page that paints slower than composites come is sent at
most ``MAX_IN_FLIGHT`` frames it has not yet reported painted, and then the newest one, never a queue."""

from __future__ import annotations

import asyncio
import json
import time

import aiohttp

from teleview.common import messages
from teleview.common.session import FRAMES, open_session, publisher
from teleview.common.testing import LOOPBACK, free_port
from teleview.operator.server import MAX_IN_FLIGHT, OperatorServer

KEY = "teleview/uav1/view/composite"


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
    server = OperatorServer(vehicle="uav1", connect=[f"tcp/{LOOPBACK}:{zenoh_port}"], port=http)
    await server.start()
    try:
        async with aiohttp.ClientSession() as client, client.ws_connect(f"http://{LOOPBACK}:{http}/ws") as ws:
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
