"""Frames waiting for the decoder: every access unit in order, of JPEGs only the newest, bounded."""

from __future__ import annotations

from teleview.common.messages import FrameHeader
from teleview.ground.frame_queue import CODED_EXTRA, FrameQueue, Received

MS = 1_000_000


def frame(t_ms: int, codec: str = "jpeg", seq: int = 0) -> Received:
    header = FrameHeader(
        seq=seq, camera="ptz", capture_ns=t_ms * MS, publish_ns=0, width=2, height=2, codec=codec
    )  # type: ignore[arg-type]
    return Received(header, t_ms * MS, b"x")


def test_every_due_access_unit_comes_in_order_but_only_the_newest_jpeg() -> None:
    q = FrameQueue(limit=4)
    for t in range(1, 4):
        q.put(frame(t))
    assert [f.capture_ns for f in q.due(10 * MS, 0)] == [3 * MS]
    for t in range(10, 15):
        q.put(frame(t, "h264", seq=t))
    assert [f.header.seq for f in q.due(20 * MS, 0)] == [10, 11, 12, 13, 14]
    assert q.dropped == 0


def test_frames_are_held_for_the_delay_and_an_older_one_is_dropped() -> None:
    q = FrameQueue(limit=4)
    q.put(frame(100, "h264", 1))
    q.put(frame(90, "h264", 2))  # older than what waits: out of order
    assert q.dropped == 1
    assert q.due(150 * MS, 100 * MS) == []  # not old enough yet
    assert [f.header.seq for f in q.due(200 * MS, 100 * MS)] == [1]


def test_a_full_queue_drops_from_the_old_end_and_counts_it() -> None:
    q = FrameQueue(limit=2)
    for t in range(2 + CODED_EXTRA + 5):
        q.put(frame(t + 1, "h264", seq=t + 1))
    due = q.due(10**12, 0)
    assert q.dropped == 5 and len(due) == 2 + CODED_EXTRA and due[0].header.seq == 6  # the decoder sees a gap
