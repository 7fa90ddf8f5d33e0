"""``teleview ground`` against ``teleview onboard``: bad input on every subscription is refused and
counted while the display keeps running on the valid traffic."""

from __future__ import annotations

import contextlib
import math
import subprocess
import sys
import time
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path

import cv2
import msgspec
import numpy as np
import zenoh

from teleview.common import chunks, keys, messages
from teleview.common.netem import PROFILES, ToxiproxyServer
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, onboard_and_ground

V = "uav1"
COMPOSITE = f"teleview/{V}/view/composite"
GROUND_HEALTH = keys.health(V, "ground")
#: The bound on a wait for the ground's next reports: a health report comes every second, but a machine
#: half as fast as this one under a busy loop took over 10 s to count a burst of bad input.
SLOW = 30.0


def put_bad_input(s: zenoh.Session) -> None:
    """Three of each bad frame, sample and access unit the ground must refuse, on every subscription."""
    jpeg = cv2.imencode(".jpg", np.zeros((108, 192, 3), np.uint8))[1].tobytes()
    good = messages.FrameHeader(camera="ptz", capture_ns=time.time_ns(), publish_ns=0, width=192, height=108)
    future = msgspec.msgpack.encode({**msgspec.structs.asdict(good), "schema": [7, 0]})
    nan = messages.AttitudeSample(capture_ns=time.time_ns(), q=(math.nan, 0.0, 0.0, 0.0))
    inf_rate = messages.AttitudeSample(
        capture_ns=time.time_ns(), q=(1.0, 0.0, 0.0, 0.0), rate=(math.inf, 0, 0)
    )
    hour_ns = 3600 * 10**9
    ahead = messages.AttitudeSample(capture_ns=time.time_ns() + hour_ns, q=(1.0, 0.0, 0.0, 0.0))
    ahead_frame = messages.FrameHeader(
        camera="ptz", capture_ns=time.time_ns() + hour_ns, publish_ns=0, width=192, height=108
    )
    for i in range(3):
        # Three distinct bad samples (a repeat of one would be counted as a repeat).
        nan, inf_rate, ahead = (msgspec.structs.replace(m, seq=i + 1) for m in (nan, inf_rate, ahead))
        s.put(keys.camera(V, "ptz"), b"\x00not a jpeg")  # no header at all
        s.put(keys.camera(V, "ptz"), jpeg, attachment=b"\xc1garbage")
        s.put(keys.camera(V, "ptz"), jpeg, attachment=future)
        s.put(
            keys.camera(V, "omni"),
            b"\xff\xd8" + b"\x00" * (9 * 1024 * 1024),
            attachment=messages.encode(good),
        )
        s.put(keys.gimbal_attitude(V), b"\x93\x01\x02")
        s.put(keys.gimbal_attitude(V), messages.encode(nan))
        s.put(keys.gimbal_attitude(V), messages.encode(inf_rate))
        # Stamps an hour ahead would push the real samples out of the history and hold every real
        # frame back behind them; an hour behind is older than anything kept.
        s.put(keys.gimbal_attitude(V), messages.encode(ahead))
        s.put(keys.camera(V, "ptz"), jpeg, attachment=messages.encode(ahead_frame))
        # Access units: truncated (its CRC says so), garbage with no start code behind a valid header,
        # a codec the key does not carry, and one no key does.
        unit = b"\x00\x00\x00\x01\x65" + bytes(range(200))
        coded = msgspec.structs.replace(
            good, camera="omni", codec="h264", keyframe=False, seq=1000 + i, crc32=zlib.crc32(unit)
        )
        s.put(keys.camera(V, "omni", "h264"), unit[:50], attachment=messages.encode(coded))
        garbage = b"garbage " * 20
        s.put(
            keys.camera(V, "omni", "h264"),
            garbage,
            attachment=messages.encode(msgspec.structs.replace(coded, crc32=zlib.crc32(garbage))),
        )
        s.put(keys.camera(V, "omni", "hevc"), unit, attachment=messages.encode(coded))  # says h264
        # A display delay that is not one, and one past the 10 s the ground holds.
        s.put(
            keys.display_delay(V),
            b"\x93garbage" if i < 2 else msgspec.msgpack.encode({"sent_ns": 1, "delay_s": 11.0}),
        )
        unknown = msgspec.msgpack.encode({**msgspec.structs.asdict(coded), "codec": "vp9"})
        s.put(keys.camera(V, "omni", "h264"), unit, attachment=unknown)


@contextlib.contextmanager
def _onboard_and_ground(
    onboard_args: Sequence[str], ground_args: Sequence[str], frames: int
) -> Iterator[tuple[Process, Probe]]:
    """Both services on loopback (no link between them), a probe on the ground's side watching the
    composite and the ground's health once ``frames`` composites came; both stopped, each cleanly, after."""
    onboard_port, ground_port = free_port(), free_port()
    onboard = Process(["onboard", "--listen", f"tcp/{LOOPBACK}:{onboard_port}", *onboard_args])
    ground = Process(["ground", "--connect", f"tcp/{LOOPBACK}:{onboard_port}",
                      "--listen", f"tcp/{LOOPBACK}:{ground_port}", *ground_args])  # fmt: skip
    probe = None
    try:
        onboard.wait_for("onboard uav1: up", 60)
        ground.wait_for("ground uav1: up", 60)
        probe = Probe([f"tcp/{LOOPBACK}:{ground_port}"])
        probe.watch(COMPOSITE)
        probe.watch(GROUND_HEALTH)
        probe.wait_count(COMPOSITE, frames, 60)
        yield ground, probe
    finally:
        if probe is not None:
            probe.close()
        codes = {"ground": ground.stop(), "onboard": onboard.stop()}  # both stopped before judging either
        assert codes == {"ground": 0, "onboard": 0}, "\n".join(ground.lines[-40:])


def test_bad_input_is_counted_and_the_display_keeps_running() -> None:
    with _onboard_and_ground([], ["--size", "640x360"], 30) as (_, probe):
        put_bad_input(probe.session)

        def health() -> dict[str, float | int | str]:
            got = probe.since(GROUND_HEALTH, 0.0) if probe else []
            return (
                {}
                if not got
                else messages.decode(got[-1][1], messages.Health).commands
                | messages.decode(got[-1][1], messages.Health).gimbal
            )

        wanted = {
            "rejected_ptz_no_header": 3,
            "rejected_ptz_malformed": 3,
            "rejected_ptz_schema": 3,
            "rejected_omni_too_large": 3,
            # Not a message, a NaN quaternion, an infinite rate: each refused at decoding (messages.Finite).
            "rejected_attitude_malformed": 9,
            "rejected_attitude_future": 3,
            "rejected_ptz_future": 3,
            "rejected_omni_damaged": 3,
            "rejected_omni_malformed": 9,  # no start code; the wrong key; an unknown codec
            "rejected_display_delay": 3,
        }
        try:
            probe.wait_until(lambda: all(int(health().get(k, 0)) >= n for k, n in wanted.items()), SLOW, "")
        except AssertionError:
            got = health()
            short = {k: (got.get(k, 0), n) for k, n in wanted.items() if int(got.get(k, 0)) < n}
            raise AssertionError(f"counted (got, wanted) after {SLOW} s: {short}") from None
        n = probe.count(COMPOSITE)
        probe.wait_count(COMPOSITE, n + 60, SLOW)  # still composing from the valid stream
        fresh_after = time.time_ns()
        probe.wait_until(  # on live frames and attitude: nothing bad got stuck in front of them
            lambda: any(
                not messages.decode(a or b"", messages.CompositeHeader).stale
                and messages.decode(a or b"", messages.CompositeHeader).ptz_capture_ns > fresh_after
                for _, _, a in probe.since(COMPOSITE, time.monotonic() - 1)
            ),
            SLOW,
            "a live composite after the bad input",
        )


def _wait_delay(probe: Probe, delay: float, since: float) -> None:
    """The composites since ``since`` come to be ``delay`` old, and the ground's health says it holds it."""

    def age() -> float:
        got = probe.since(COMPOSITE, since)
        return messages.decode(got[-1][2] or b"", messages.CompositeHeader).content_age_s if got else -1.0

    def held() -> float:
        got = probe.since(GROUND_HEALTH, since)
        return (
            float(messages.decode(got[-1][1], messages.Health).stages["display"]["delay_s"]) if got else -1.0
        )

    probe.wait_until(lambda: abs(age() - delay) < 0.15, 20, f"content age {delay} s")
    probe.wait_until(lambda: held() == delay, SLOW, f"health: display delay {delay} s")


def test_the_display_delay_set_while_the_ground_runs_holds_the_frames_that_long() -> None:
    """``display/delay`` (a study session's next case): the composites' content age follows it, and the
    ground's health says the delay it holds."""
    with _onboard_and_ground(["--ptz-fps", "15"], ["--size", "320x180", "--delay", "0.2"], 10) as (
        ground,
        probe,
    ):
        for delay in (1.2, 0.2):
            probe.put(keys.display_delay(V), messages.encode(messages.DisplayDelay(sent_ns=1, delay_s=delay)))
            ground.wait_for(f"display delay now {delay:.2f} s", 10)
            _wait_delay(probe, delay, time.monotonic())


def test_rerun_recording_holds_every_stream(tmp_path: Path) -> None:
    rerun_cli = str(Path(sys.executable).with_name("rerun"))
    # Opt out of the viewer's usage statistics first: a local setting, nothing leaves this machine.
    subprocess.run([rerun_cli, "analytics", "disable"], capture_output=True, check=True, timeout=60)
    port = free_port()
    onboard = Process(["onboard", "--listen", f"tcp/{LOOPBACK}:{port}"])
    rrd = tmp_path / "ground.rrd"
    ground = Process(
        ["ground", "--connect", f"tcp/{LOOPBACK}:{port}", "--size", "640x360", "--rerun", f"save:{rrd}"]
    )
    probe = None
    try:
        onboard.wait_for("onboard uav1: up", 60)
        ground.wait_for("ground uav1: up", 60)
        probe = Probe([f"tcp/{LOOPBACK}:{port}"])
        probe.watch(keys.camera(V, "omni", "h264"))
        probe.wait_count(keys.camera(V, "omni", "h264"), 20, 60)  # a couple of seconds of everything
    finally:
        if probe is not None:
            probe.close()
        codes = {"ground": ground.stop(), "onboard": onboard.stop()}
    assert codes == {"ground": 0, "onboard": 0}
    verify = subprocess.run(
        [rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60, check=False
    )
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run(
        [rerun_cli, "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60, check=False
    )
    for entity in (
        "/view/composite",
        "/camera/ptz",
        "/camera/omni",
        "/camera/omni/ptz_footprint",
        "/gimbal/yaw_deg",
        "/latency/arrival_to_publish_ms",
        "/latency/content_age_ms",
    ):
        assert entity in printed.stdout, entity
    bad = subprocess.run(
        [sys.executable, "-m", "teleview.common.cli", "ground", "--rerun", "elsewhere"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert bad.returncode == 2 and "spawn, connect, save:PATH" in bad.stderr


def test_jitter_reordering_and_duplicates_are_absorbed(toxiproxy: ToxiproxyServer) -> None:
    """Over the wifi-bad profile (80±40 ms), attitude samples repeated or arriving out of order go into the
    history (duplicates counted), and a frame older than the one on display is dropped and counted: the
    composite's PTZ content never goes back in time."""
    # Little video: on this 1 MB/s link a full camera rate queues the attitude behind frames for seconds
    # (what the link controller is for, not this test), and the repeats below must reach the ground after
    # the originals they repeat.
    with onboard_and_ground(
        toxiproxy,
        "jitter",
        PROFILES["wifi-bad"],
        # JPEG: an old frame is sent back below, and a JPEG stands on its own
        onboard_args=["--ptz-fps", "5", "--omni-fps", "2", "--encoding", "jpeg"],
    ) as cell:
        probe = Probe([cell.ground_endpoint])
        drone = Probe([cell.onboard_endpoint])
        try:
            for key in (COMPOSITE, GROUND_HEALTH):
                probe.watch(key)
            drone.watch(keys.gimbal_attitude(V))
            drone.watch(keys.camera(V, "ptz"))
            probe.wait_count(COMPOSITE, 30, 60)
            drone.wait_count(keys.camera(V, "ptz"), 20, 30)
            real = [
                messages.decode(b, messages.AttitudeSample)
                for _, b, _ in drone.since(keys.gimbal_attitude(V), 0)
            ]
            # Frames may come in pieces on this link (teleview.common.chunks): put them together as the ground
            # does, and send an old one back whole.
            assembler, frames = chunks.Assembler(), []
            for _, piece, att in drone.since(keys.camera(V, "ptz"), 0):
                whole = assembler.add(messages.decode(att or b"", messages.FrameHeader), piece)
                if whole is not None:
                    frames.append(whole)
            old_frame, jpeg = frames[-3]

            def health() -> dict[str, float | int | str]:
                got = probe.since(GROUND_HEALTH, 0.0) if probe else []
                h = messages.decode(got[-1][1], messages.Health) if got else None
                return {} if h is None else h.commands | h.gimbal

            def duplicates(h: dict[str, float | int | str]) -> int:
                # A repeat is caught by its number and stamp, or, once the ground has forgotten those
                # (it keeps the last RECENT_ATTITUDE), by the history's own check of the mapped stamp; a
                # loaded full run counted all five there once.
                return int(h.get("rejected_attitude_duplicate", 0)) + int(
                    h.get("history_rejected_duplicate", 0)
                )

            before = duplicates(health())
            s = probe.session
            for sample in real[-5:]:  # repeated: the ground has had each of these already
                s.put(keys.gimbal_attitude(V), messages.encode(sample))
            a, b = real[-3], real[-2]  # between two it has: late, out of order
            between = messages.AttitudeSample(
                capture_ns=(a.capture_ns + b.capture_ns) // 2, q=a.q, rate=a.rate
            )
            s.put(keys.gimbal_attitude(V), messages.encode(between))
            # Older than on display: once the composite shows a frame captured well after it.
            probe.wait_until(
                lambda: (
                    messages.decode(
                        probe.since(COMPOSITE, 0)[-1][2] or b"", messages.CompositeHeader
                    ).ptz_capture_ns
                    > old_frame.capture_ns + 100_000_000
                ),
                SLOW,
                "the ground to show a newer frame",
            )
            s.put(keys.camera(V, "ptz"), jpeg, attachment=messages.encode(old_frame))

            def counted() -> bool:
                h = health()
                return duplicates(h) - before >= 5 and int(h.get("rejected_ptz_out_of_order", 0)) >= 1

            try:
                probe.wait_until(counted, SLOW, "the repeated samples and the old frame to be counted")
            except AssertionError as exc:
                raise AssertionError(f"{exc}: {health()}") from exc
            shown = [
                messages.decode(att or b"", messages.CompositeHeader).ptz_capture_ns
                for _, _, att in probe.since(COMPOSITE, 0)
            ]
            assert shown == sorted(shown), "the composite's PTZ frame went back in time"
            assert int(health().get("history_rejected_too_old", 0)) == 0
        finally:
            probe.close()
            drone.close()
