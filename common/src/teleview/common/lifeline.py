"""A service's ties to the process that started it (``teleview demo``): the child says when it is up, and
stops when its parent is gone, however the parent ended (a SIGKILL included).

The parent hands each child two pipe ends, named in the environment: ``TELEVIEW_READY_FD``, which the
child writes once it is up (end-of-file without a word: it exited first), and ``TELEVIEW_PARENT_FD``, the
read end of a pipe whose write end only the parent holds, so that a read returns end-of-file once the
parent has exited. A service not started this way finds neither and is not affected.
"""

from __future__ import annotations

import logging
import os
import select
import subprocess
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import IO

READY_FD = "TELEVIEW_READY_FD"
PARENT_FD = "TELEVIEW_PARENT_FD"

log = logging.getLogger("teleview.lifeline")


def _take_fd(name: str) -> int | None:
    """The descriptor named by environment variable ``name``, removed from the environment so that
    processes this one starts do not take it for theirs."""
    text = os.environ.pop(name, None)
    if text is None:
        return None
    try:
        fd = int(text)
        os.set_inheritable(fd, False)
    except (ValueError, OSError) as exc:
        log.warning("%s=%s is not an open descriptor (%s): ignored", name, text, exc)
        return None
    return fd


def notify_ready() -> None:
    """Tell the parent this service is up (once; nothing when no parent asked)."""
    fd = _take_fd(READY_FD)
    if fd is None:
        return
    try:
        os.write(fd, b"up\n")
    except OSError as exc:  # the parent is gone: the parent watch stops this service
        log.debug("could not tell the parent we are up: %s", exc)
    finally:
        os.close(fd)


def watch_parent(on_gone: Callable[[], None]) -> None:
    """Call ``on_gone`` (on a thread of its own) when the parent that started this process has exited."""
    fd = _take_fd(PARENT_FD)
    if fd is None:
        return

    def run() -> None:
        try:
            while os.read(fd, 64):  # the parent never writes: a read returns at end-of-file
                pass
        except OSError as exc:
            log.debug("parent pipe: %s", exc)
        finally:
            os.close(fd)
        log.warning("the parent process is gone: stopping")
        on_gone()

    threading.Thread(target=run, name="parent-watch", daemon=True).start()


@dataclass
class Child:
    """A process started by :class:`Lifeline`; ``up`` once it has said so."""

    name: str
    proc: subprocess.Popen[bytes]
    ready_fd: int | None  # our read end of its readiness pipe, until it has said it is up or exited
    up: bool = False


class Lifeline:
    """The parent's side: children spawned through it are told its end, and say when they are up."""

    def __init__(self) -> None:
        self.children: dict[str, Child] = {}
        # The write end stays in this process only (os.pipe's ends are not inherited across exec).
        self._read_end, self._write_end = os.pipe()
        self._ends: tuple[int, ...] = (self._read_end, self._write_end)

    def spawn(
        self, name: str, argv: Sequence[str], *, env: Mapping[str, str], output: IO[bytes] | None = None
    ) -> Child:
        """``output``: where the child's stdout and stderr go (default: this process's)."""
        ready_read, ready_write = os.pipe()
        try:
            proc = subprocess.Popen(
                argv,
                stdout=output,
                stderr=output,
                start_new_session=True,
                env={**env, PARENT_FD: str(self._read_end), READY_FD: str(ready_write)},
                pass_fds=(self._read_end, ready_write),
            )
        except OSError:
            os.close(ready_read)
            raise
        finally:
            os.close(ready_write)
        child = self.children[name] = Child(name, proc, ready_read)
        return child

    def wait_up(self, stop: threading.Event, timeout: float) -> Child | None:
        """Wait until every child has said it is up: ``None``, or the first child that exited before it
        did, or one still not up after ``timeout`` s (its ``proc.poll()`` tells which). Returns ``None``
        early when ``stop`` is set."""
        deadline = time.monotonic() + timeout
        while not stop.is_set():
            waiting = {c.ready_fd: c for c in self.children.values() if c.ready_fd is not None}
            if not waiting:
                return None
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return next(iter(waiting.values()))
            # Readiness or an exit (end-of-file) on any pipe; wakes at least every 0.2 s for ``stop``.
            readable, _, _ = select.select(list(waiting), [], [], min(remaining, 0.2))
            for fd in readable:
                child = waiting[fd]
                child.up = bool(os.read(fd, 64))
                os.close(fd)
                child.ready_fd = None
                if not child.up:
                    child.proc.wait()  # it closed the pipe by exiting
                    return child
        return None

    def close(self) -> None:
        """Let go of the pipes; children still running see their parent gone and stop."""
        for child in self.children.values():
            if child.ready_fd is not None:
                os.close(child.ready_fd)
                child.ready_fd = None
        for fd in self._ends:
            os.close(fd)
        self._ends = ()
