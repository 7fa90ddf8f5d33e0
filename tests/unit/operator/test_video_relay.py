"""The video relay's newest-wins by GOP, on the event loop: a page whose socket does not drain loses the
rest of a GOP at once and gets nothing of that camera until the stream's next keyframe, which it does not
ask for (a page joining does, at most every KEYFRAME_EVERY_S)."""

from __future__ import annotations

import asyncio

from teleview.common import messages
from teleview.operator.video_relay import MAX_QUEUED_UNITS, VideoRelay
from teleview.operator.viewer import Viewer


class StuckSocket:
    """A page's socket whose buffers are full: nothing sent ever completes."""

    closed = False

    def __init__(self) -> None:
        self.sent: list[bytes | str] = []
        self.never = asyncio.Event()

    async def send_bytes(self, data: bytes) -> None:
        self.sent.append(data)
        await self.never.wait()

    async def send_str(self, data: str) -> None:
        self.sent.append(data)
        await self.never.wait()


def _unit(seq: int, keyframe: bool) -> messages.FrameHeader:
    return messages.FrameHeader(
        camera="ptz",
        capture_ns=seq,
        publish_ns=seq,
        width=64,
        height=36,
        codec="h264",
        keyframe=keyframe,
        seq=seq,
    )


def test_a_page_that_does_not_drain_drops_the_rest_of_the_gop_and_resumes_at_a_keyframe() -> None:
    async def scenario() -> None:
        asked: list[tuple[str, str]] = []
        viewer = Viewer("pilot-1", StuckSocket(), "uav1", composing=True)  # type: ignore[arg-type]
        relay = VideoRelay({viewer.name: viewer}, lambda v, c: asked.append((v, c)))
        relay.join(viewer)
        stream = relay.streams[viewer.name]
        relay._unit("uav1", _unit(1, False), b"delta")  # before any keyframe: nothing
        assert not stream.units["ptz"] and asked == [("uav1", "ptz"), ("uav1", "omni")]
        relay._unit("uav1", _unit(2, True), b"key")
        await asyncio.sleep(0)  # the sender takes the keyframe and is stuck sending it
        for seq in range(3, 3 + MAX_QUEUED_UNITS):
            relay._unit("uav1", _unit(seq, False), b"delta")
        assert len(stream.units["ptz"]) == MAX_QUEUED_UNITS
        relay._unit("uav1", _unit(100, False), b"delta")  # one too many: the GOP's rest goes
        assert not stream.units["ptz"] and "ptz" in stream.skipping
        assert stream.dropped["ptz"] == MAX_QUEUED_UNITS + 1
        relay._unit("uav1", _unit(101, False), b"delta")
        assert not stream.units["ptz"]
        relay._unit("uav1", _unit(102, True), b"key")
        assert len(stream.units["ptz"]) == 1 and "ptz" not in stream.skipping
        # No keyframe was asked for on the page's account: it waited for the stream's next one.
        assert asked == [("uav1", "ptz"), ("uav1", "omni")] and relay.counts["keyframe_limited"] == 0

    asyncio.run(scenario())
