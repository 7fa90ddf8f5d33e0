"""systemd's service notifications (``sd_notify(3)``): ``READY=1`` once a service is up, ``WATCHDOG=1``
from its health beat (a unit with ``WatchdogSec=`` restarts a service whose beat stops), ``STOPPING=1``.

The protocol is one datagram of ``KEY=VALUE`` lines to the AF_UNIX socket named in ``$NOTIFY_SOCKET``
(a leading ``@``: Linux's abstract namespace). Ours rather than a library: ``systemd-python`` needs
libsystemd's headers to build, and ``sdnotify`` is these few lines, unmaintained since 2017. Without
``$NOTIFY_SOCKET`` (not under systemd, or a unit that does not ask) every call does nothing.
"""

from __future__ import annotations

import logging
import os
import socket
import threading

ENV = "NOTIFY_SOCKET"
log = logging.getLogger("teleview.sd_notify")
_lock = threading.Lock()


def notify(state: str) -> bool:
    """Send ``state`` (e.g. ``"READY=1"``) to systemd; True if it went, False if there is no one to tell
    (or the socket refused it: said once in the log, and the service goes on)."""
    address = os.environ.get(ENV, "")
    if not address:
        return False
    target = "\0" + address[1:] if address.startswith("@") else address
    try:
        with _lock, socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.sendto(state.encode(), target)
    except OSError as exc:
        log.warning("cannot notify systemd at %s (%s): %s", address, state.partition("=")[0], exc)
        return False
    return True


def watchdog_s() -> float | None:
    """The unit's watchdog period (``$WATCHDOG_USEC``, for this process), or None without one."""
    usec, pid = os.environ.get("WATCHDOG_USEC", ""), os.environ.get("WATCHDOG_PID", "")
    if not usec.isdigit() or (pid and pid != str(os.getpid())):
        return None
    return int(usec) / 1e6
