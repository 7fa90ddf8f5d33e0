"""Giving freed image memory back to the operating system.

A service frees every frame it has finished with, but glibc's allocator keeps what was freed: once a
frame-sized buffer has been freed, glibc raises its mmap threshold and serves later frames from the heap
arena of the thread that asked (Zenoh's receive threads, the decoder), and a burst of frames, such as the
one that arrives when a link comes back after an outage, leaves each arena larger for good. Measured on the
ground across six 15 s outages: resident memory +3.5-4.8 MB once, then flat, all of it in one 64 MB-aligned
anonymous mapping (a thread arena) and all of it free.

:class:`MemoryReturner` calls ``malloc_trim(0)``, which hands the free pages of every arena back; the
services call it once a second from their health loops (0.3-5 ms a call, measured on the ground). A fixed
mmap threshold would do the same per frame, but every decoded frame then faults in fresh pages (twice the
decode CPU, measured). Elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys
from collections.abc import Callable

log = logging.getLogger(__name__)


def _malloc_trim() -> Callable[[int], int] | None:
    if not sys.platform.startswith("linux"):
        return None
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
        trim = libc.malloc_trim  # glibc only; musl has none
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


class MemoryReturner:
    """:meth:`release` gives the allocator's free pages back; call it from a loop that runs anyway."""

    def __init__(self) -> None:
        self._trim = _malloc_trim()
        if self._trim is None:
            log.debug("memory: no malloc_trim here; freed memory stays with the allocator")

    @property
    def available(self) -> bool:
        return self._trim is not None

    def release(self) -> bool:
        """Give freed memory back now; True if the allocator could do it."""
        if self._trim is None:
            return False
        self._trim(0)
        return True
