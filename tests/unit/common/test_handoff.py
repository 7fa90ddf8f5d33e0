"""The two hand-offs between threads: newest-wins (:class:`Latest`) and in-order with a due time
(:class:`InOrder`): in order, never early, bounded, waking exactly when there is something to take."""

from __future__ import annotations

import threading
import time

import pytest

from teleview.common.handoff import Delay, InOrder, Latest, emit_when_due, take_first

MS = 1_000_000


def test_latest_keeps_the_newest_and_counts_what_nobody_took() -> None:
    slot: Latest[int] = Latest()
    assert slot.take(0.0) is None and slot.peek() is None
    assert slot.put(1) is False
    assert slot.put(2) is True  # 1 was never taken
    assert slot.overwritten == 1
    assert slot.take(0.0) == 2
    assert slot.take(0.0) is None  # taken: nothing new
    assert slot.peek() == 2  # but still there to look at
    slot.update(lambda old: None if old is None else old + 1)
    assert slot.take(0.0) == 3
    slot.update(lambda old: None)  # no change: nothing new to take
    assert slot.take(0.0) is None


def test_latest_wakes_a_waiting_taker_at_once_and_close_releases_it() -> None:
    slot: Latest[str] = Latest()
    got: list[str | None] = []
    waiting = threading.Thread(target=lambda: got.append(slot.take(10.0)))
    waiting.start()
    slot.put("a")
    waiting.join(5.0)
    assert got == ["a"]
    released = threading.Thread(target=lambda: got.append(slot.take(10.0)))
    started = time.monotonic()
    released.start()
    slot.close()
    released.join(5.0)
    assert got == ["a", None] and time.monotonic() - started < 5.0 and slot.closed
    slot.reopen()
    slot.put("b")
    assert slot.take(1.0) == "b"


def test_in_order_holds_each_item_until_its_stamp_plus_the_delay() -> None:
    now = [1000 * MS]
    q: InOrder[int] = InOrder(delay=Delay(0.1), clock=lambda: now[0])
    q.put(1, 1000 * MS)
    q.put(2, 1010 * MS)
    assert q.take_due() == [] and q.next_due_ns() == 1100 * MS
    now[0] = 1105 * MS
    assert q.take_due() == [1]
    now[0] = 1200 * MS
    assert q.take_due() == [2]
    q.put(3)  # no stamp: due at once
    assert q.take_due() == [3]
    with pytest.raises(ValueError, match="cannot be negative"):
        Delay(-1.0)
    with pytest.raises(ValueError, match="at least one item"):
        InOrder(limit=0)


def test_a_waiting_take_wakes_when_the_oldest_falls_due_never_earlier() -> None:
    q: InOrder[int] = InOrder(delay=Delay(0.2))
    stamp = time.time_ns()
    q.put(7, stamp)
    assert q.take(timeout=5.0) == [7]
    assert time.time_ns() >= stamp + 200 * MS
    assert time.time_ns() - stamp < 2_000 * MS  # and not much later


def test_a_shorter_delay_releases_a_waiting_take_at_once() -> None:
    delay = Delay(30.0)
    q: InOrder[int] = InOrder(delay=delay)
    q.put(1, time.time_ns())
    got: list[list[int]] = []
    taker = threading.Thread(target=lambda: got.append(q.take(timeout=20.0)))
    taker.start()
    taker.join(0.2)
    assert taker.is_alive()  # asleep on the 30 s due time; the delay's change must wake it
    started = time.monotonic()
    delay.set(0.0)
    taker.join(10.0)
    assert got == [[1]] and time.monotonic() - started < 5.0


def test_a_bounded_queue_drops_the_oldest_refuses_the_out_of_order_and_follows_its_limit() -> None:
    bound = [3]
    q: InOrder[int] = InOrder(limit=lambda: bound[0], in_order=True)
    pushed = [p for i in range(10) for p in q.put(i, i * MS)]
    assert pushed == list(range(7)) and q.dropped == 7
    assert q.put(99, 5 * MS) == [99] and q.refused == 1  # older than what is held
    assert q.put(10, 10 * MS, limit=5) == []  # this item's own bound
    bound[0] = 1
    assert q.put(11, 11 * MS) == [7, 8, 9, 10]
    assert q.take_due() == [11] and q.clear() == 0


def test_a_blocking_queue_holds_the_producer_back_until_the_consumer_takes() -> None:
    q: InOrder[int] = InOrder(limit=1, block=True)
    q.put(0)
    done = threading.Event()

    def producer() -> None:
        q.put(1)  # waits: 0 still holds the place
        done.set()

    thread = threading.Thread(target=producer)
    thread.start()
    assert not done.wait(0.2)  # held back, not dropped
    assert q.take(1.0) == [0]
    assert done.wait(5.0)
    assert q.take(1.0) == [1] and q.dropped == 0
    q.put(2)
    refused: list[list[int]] = []
    late = threading.Thread(target=lambda: refused.append(q.put(3)))
    late.start()
    q.close()
    late.join(5.0)
    assert refused == [[3]]  # the close released it, not handed over
    assert q.take(0.0) == [2]  # what was handed over before the close is still taken
    assert q.take(1.0) == []


def test_emit_when_due_hands_each_over_in_order_until_closed() -> None:
    q: InOrder[int] = InOrder(delay=Delay(0.05), limit=3)
    out: list[int] = []
    three = threading.Event()

    def emit(item: int) -> None:
        out.append(item)
        if len(out) == 3:
            three.set()

    thread = threading.Thread(target=emit_when_due, args=(q, emit))
    thread.start()
    now = time.time_ns()
    for i in range(5):
        q.put(i, now + i)
    assert three.wait(5.0)
    q.close()
    thread.join(5.0)
    assert out == [2, 3, 4] and q.dropped == 2 and not thread.is_alive()


def test_one_consumer_takes_from_queues_sharing_a_condition_in_their_order() -> None:
    shared = threading.Condition()
    now = [1000 * MS]
    first: InOrder[str] = InOrder(cond=shared, clock=lambda: now[0])
    second: InOrder[str] = InOrder(cond=shared, delay=Delay(0.1), clock=lambda: now[0])
    second.put("omni", 1000 * MS)
    first.put("ptz", 1000 * MS)
    assert take_first([first, second]) == (0, ["ptz"])  # the first queue's before the second's
    now[0] = 1100 * MS
    assert take_first([first, second]) == (1, ["omni"])
    got: list[tuple[int, list[str]]] = []
    taker = threading.Thread(target=lambda: got.append(take_first([first, second])))
    taker.start()
    taker.join(0.2)
    assert taker.is_alive()  # nothing due in either: it waits
    second.put("late", 0)  # long due: wakes it at once
    taker.join(5.0)
    assert got == [(1, ["late"])]
    first.close()
    second.close()
    assert take_first([first, second]) == (-1, [])
    with pytest.raises(ValueError, match="shared condition"):
        take_first([first, InOrder()])
