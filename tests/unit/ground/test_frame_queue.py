"""Frames waiting for the decoder: every access unit in order, of JPEGs only the newest, bounded by what
the display delay needs, held for that delay."""

from __future__ import annotations

from teleview.common.handoff import Delay
from teleview.common.messages import FrameHeader
from teleview.ground.frame_queue import CODED_EXTRA, Received, frame_queue, put_frame, queue_limit, to_decode

MS = 1_000_000


def frame(t_ms: int, codec: str = "jpeg", seq: int = 0) -> Received:
    header = FrameHeader(
        seq=seq, camera="ptz", capture_ns=t_ms * MS, publish_ns=0, width=2, height=2, codec=codec
    )  # type: ignore[arg-type]
    return Received(header, t_ms * MS, b"x")


def test_every_due_access_unit_comes_in_order_but_only_the_newest_jpeg() -> None:
    q = frame_queue(Delay(0.0))
    for t in range(1, 4):
        put_frame(q, frame(t))
    assert [f.capture_ns for f in to_decode(q.take_due(10 * MS))] == [3 * MS]
    for t in range(10, 15):
        put_frame(q, frame(t, "h264", seq=t))
    assert [f.header.seq for f in to_decode(q.take_due(20 * MS))] == [10, 11, 12, 13, 14]
    assert q.dropped == 0


def test_frames_are_held_for_the_delay_and_an_older_one_is_refused() -> None:
    delay = Delay(0.1)
    q = frame_queue(delay)
    put_frame(q, frame(100, "h264", 1))
    put_frame(q, frame(90, "h264", 2))  # older than what waits: out of order
    assert q.refused == 1
    assert q.take_due(150 * MS) == []  # not old enough yet
    assert [f.header.seq for f in q.take_due(200 * MS)] == [1]
    put_frame(q, frame(300, "h264", 3))
    delay.set(0.0)  # the ground's delay changed: the queue reads it
    assert [f.header.seq for f in q.take_due(300 * MS)] == [3]


def test_a_full_queue_drops_from_the_old_end_and_counts_it() -> None:
    q = frame_queue(Delay(0.0))
    limit = queue_limit(0.0)
    for t in range(limit + CODED_EXTRA + 5):
        put_frame(q, frame(t + 1, "h264", seq=t + 1))
    due = q.take_due(10**12)
    assert q.dropped == 5 and len(due) == limit + CODED_EXTRA and due[0].header.seq == 6  # a gap to see


def test_the_bound_follows_the_delay() -> None:
    delay = Delay(0.0)
    q = frame_queue(delay)
    assert q.limit == queue_limit(0.0)
    delay.set(2.0)
    assert q.limit == queue_limit(2.0) > queue_limit(0.0)
