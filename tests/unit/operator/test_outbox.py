"""The operator's outbox signs and puts on a thread of its own, in the order it was given, and sends
everything given before it closes: the event loop that serves the pages never waits for either."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from teleview.common import keys, messages
from teleview.common.certs import make_certs
from teleview.common.clock import RemoteClock
from teleview.common.command_auth import CommandSigner
from teleview.common.session import COMMANDS, open_session, publisher
from teleview.harness.processes import LOOPBACK, free_port
from teleview.operator.outbox import Outbox

V = "uav1"


class WhereSigned(CommandSigner):
    """The operator's signer, noting the thread each command is signed on."""

    threads: list[str]

    def attachment(self, key: str, payload: bytes, *, receiver: RemoteClock | None = None) -> bytes:
        self.threads.append(threading.current_thread().name)
        return super().attachment(key, payload, receiver=receiver)


def test_commands_are_signed_and_put_off_the_callers_thread_in_order_and_all_sent_on_close(
    tmp_path: Path,
) -> None:
    pair = make_certs(tmp_path / "pki", ["operator1"]).hosts["operator1"]
    signer = WhereSigned(*pair)
    signer.threads = []
    port = free_port()
    vehicle = open_session(listen=[f"tcp/{LOOPBACK}:{port}"])
    station = open_session(connect=[f"tcp/{LOOPBACK}:{port}"])
    got: list[float] = []
    arrived = threading.Condition()

    def on_command(sample: object) -> None:
        cmd = messages.decode(sample.payload.to_bytes(), messages.GimbalCommand)  # type: ignore[attr-defined]
        with arrived:
            got.append(cmd.yaw)
            arrived.notify_all()

    sub = vehicle.declare_subscriber(keys.gimbal_cmd(V), on_command)
    try:
        pub = publisher(station, keys.gimbal_cmd(V), COMMANDS)
        outbox = Outbox({V: pub}, {}, signer, {V: RemoteClock(keys.clock(V))})
        probe = messages.GimbalCommand(sent_ns=time.time_ns(), yaw=-1.0, source="test")
        deadline = time.monotonic() + 30
        while not got:  # until the two sessions have met
            assert time.monotonic() < deadline, "no command arrived"
            outbox.gimbal(V, probe)
            with arrived:
                arrived.wait_for(lambda: bool(got), 0.2)
        for i in range(20):
            outbox.gimbal(V, messages.GimbalCommand(sent_ns=time.time_ns(), yaw=float(i), source="test"))
        outbox.close()  # returns once all twenty are put
        with arrived:
            assert arrived.wait_for(lambda: got[-1:] == [19.0], 10), got
        assert [y for y in got if y >= 0] == [float(i) for i in range(20)], got  # in order, none lost
        assert set(signer.threads) == {"operator-outbox_0"}, set(signer.threads)  # never the caller's
        assert outbox.sent == len(signer.threads) and outbox.failed == 0
        outbox.gimbal(V, probe)  # after close: counted, not raised
        assert outbox.failed == 1
    finally:
        sub.undeclare()
        station.close()
        vehicle.close()
