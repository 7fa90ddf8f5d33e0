"""The pages' commands on their way to the vehicles: signed and put on a thread of their own, in the order
they were given, so the event loop serving the pages never waits for a signature or a put."""

from __future__ import annotations

import concurrent.futures
import logging
import time
from collections.abc import Callable, Mapping

import zenoh

from teleview.common import keys, messages
from teleview.common.clock import RemoteClock
from teleview.common.command_auth import CommandSigner

log = logging.getLogger("teleview.operator")


class Outbox:
    def __init__(
        self,
        commands: Mapping[str, zenoh.Publisher],
        delays: Mapping[str, zenoh.Publisher],
        signer: CommandSigner | None,
        clocks: Mapping[str, RemoteClock],
    ) -> None:
        """``commands``/``delays``: each vehicle's gimbal command and display delay publisher;
        ``clocks``: each vehicle's, for a ``signer`` to stamp its commands by."""
        self._commands, self._delays = dict(commands), dict(delays)
        self._signer, self._clocks = signer, dict(clocks)
        self._worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="operator-outbox")
        self.sent = 0  # written by the worker only
        self.failed = 0
        self._closed = False

    def gimbal(self, vehicle: str, cmd: messages.GimbalCommand) -> None:
        self._submit(self._put_command, vehicle, messages.encode(cmd))

    def display_delay(self, vehicle: str, delay_s: float) -> None:
        delay = messages.DisplayDelay(sent_ns=time.time_ns(), delay_s=delay_s)
        self._submit(self._delays[vehicle].put, messages.encode(delay))

    def _submit(self, fn: Callable[..., None], *args: object) -> None:
        if self._closed:  # a page that left as the service stopped: its stop went with the others
            self.failed += 1
            log.warning("operator: a command after the outbox closed was not sent")
            return
        self._worker.submit(fn, *args).add_done_callback(self._done)

    def _done(self, future: concurrent.futures.Future[None]) -> None:
        exc = future.exception()
        if exc is not None:  # a put on a closed session as the service stops; said, never raised
            self.failed += 1
            log.warning("operator: a command was not sent: %s", exc)

    def _put_command(self, vehicle: str, payload: bytes) -> None:
        if self._signer is None:
            self._commands[vehicle].put(payload)
        else:  # who sent it, for a vehicle that takes commands from named senders only
            key = keys.gimbal_cmd(vehicle)
            signature = self._signer.attachment(key, payload, receiver=self._clocks[vehicle])
            self._commands[vehicle].put(payload, attachment=signature)
        self.sent += 1

    def close(self) -> None:
        """Everything given is sent (the stop a leaving pilot's page made, too), then the thread ends."""
        self._closed = True
        self._worker.shutdown(wait=True)
