"""CPU priority for bulk work: video capture, coding and decoding yield the CPU to the threads that carry
commands and attitude, so a stick input is not queued behind a JPEG encoder on a busy onboard computer.

Linux schedules threads as tasks and gives each its own niceness, so raising the calling thread's niceness
(which any user may do) leaves the rest of the process at its own priority. Elsewhere niceness is
per-process and nothing is changed.
"""

from __future__ import annotations

import logging
import os
import sys
import threading

log = logging.getLogger(__name__)

BULK_NICE = 10
"""Niceness added to bulk threads: under contention they get about a tenth of a normal thread's share."""


def run_as_bulk(increment: int = BULK_NICE) -> bool:
    """Lower the calling thread's CPU priority by ``increment`` (Linux only); True if it was lowered.

    Threads the caller starts afterwards inherit the lowered priority.
    """
    if increment <= 0 or not sys.platform.startswith("linux"):
        return False
    tid = threading.get_native_id()
    try:
        current = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, current + increment))
    except OSError as e:  # a sandbox that forbids it: the thread keeps running at normal priority
        log.warning("cannot lower the priority of thread %s: %s", threading.current_thread().name, e)
        return False
    return True
