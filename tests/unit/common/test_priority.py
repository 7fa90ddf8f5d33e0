"""Bulk threads run at a lower priority; the rest of the process keeps its own."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from teleview.common.priority import BULK_NICE, run_as_bulk


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread niceness is Linux's")
def test_only_the_calling_thread_is_lowered() -> None:
    main_nice = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    seen: dict[str, int | bool] = {}

    def bulk() -> None:
        seen["lowered"] = run_as_bulk()
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    worker = threading.Thread(target=bulk)
    worker.start()
    worker.join(5)
    assert seen["lowered"] is True
    assert seen["nice"] == min(19, main_nice + BULK_NICE)
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == main_nice
    assert run_as_bulk(0) is False  # nothing to do
