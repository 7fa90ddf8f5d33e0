"""The display loop hands each composite to the encoder thread: none lost, in order, released on close."""

from __future__ import annotations

import threading

from teleview.ground.handoff import Handoff


def test_every_item_arrives_in_order_and_the_producer_waits_for_a_free_place() -> None:
    handoff: Handoff[int] = Handoff()
    taken: list[int] = []
    first_taken = threading.Event()
    release = threading.Event()

    def consumer() -> None:
        while (item := handoff.take()) is not None:
            taken.append(item)
            first_taken.set()
            release.wait(5)  # a slow encoder

    thread = threading.Thread(target=consumer)
    thread.start()
    assert handoff.put(0)
    assert first_taken.wait(5)
    assert handoff.put(1)  # the place is free again while 0 is being encoded
    blocked = threading.Event()
    done = threading.Event()

    def producer() -> None:
        blocked.set()
        handoff.put(2)  # waits: 1 still holds the place
        done.set()

    t2 = threading.Thread(target=producer)
    t2.start()
    assert blocked.wait(5)
    assert not done.wait(0.2)  # held back by the encoder, not dropped
    release.set()
    assert done.wait(5)
    handoff.close()
    thread.join(5)
    t2.join(5)
    assert taken == [0, 1, 2]


def test_close_releases_a_waiting_producer_and_consumer() -> None:
    handoff: Handoff[str] = Handoff()
    assert handoff.put("a")
    results: list[bool] = []
    t = threading.Thread(target=lambda: results.append(handoff.put("b")))
    t.start()
    handoff.close()
    t.join(5)
    assert results == [False]
    assert handoff.take() == "a"  # what was handed over before the close is still taken
    assert handoff.take() is None
