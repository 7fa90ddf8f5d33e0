"""The MAVLink gimbal driver against a scripted MAVLink peer on loopback UDP."""

from __future__ import annotations

import hashlib
import itertools
import math
import threading
from pathlib import Path

import numpy as np
import pytest

from teleview.common.devices import MavlinkGimbal
from teleview.common.geometry import euler_from_quat, quat_from_euler
from teleview.onboard.gimbal.base import AttitudeReading, GimbalError
from teleview.onboard.gimbal.mavlink import MavlinkGimbalDriver
from teleview.onboard.gimbal.mavlink_link import BootClock, MavlinkLink, load_signing_key, mavlink2

LOOP = "127.0.0.1"
VEHICLE = mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME


class Device:
    """A scripted gimbal device/autopilot: it answers the driver's heartbeats with what a test sends."""

    def __init__(self, key: bytes | None = None) -> None:
        self.link = MavlinkLink(bind=(LOOP, 0), peer=None, system_id=1, component_id=154, key=key, link_id=3)

    def wait_for_driver(self) -> None:
        for _ in range(50):
            if any(m.get_type() == "HEARTBEAT" for m, _ in self.link.poll(0.1)):
                return
        raise AssertionError("the driver sent no heartbeat")

    def attitude(self, boot_ms: int, q: np.ndarray, flags: int) -> None:
        self.link.send(
            self.link.mav.gimbal_device_attitude_status_encode(
                0, 0, boot_ms, flags, list(map(float, q)), 0.0, 0.0, 0.1, 0
            )
        )

    def body(self, boot_ms: int, q: np.ndarray) -> None:
        self.link.send(self.link.mav.attitude_quaternion_encode(boot_ms, *map(float, q), 0.0, 0.0, 0.0))


def driver_for(
    device: Device, key_file: Path | None = None
) -> tuple[MavlinkGimbalDriver, list[AttitudeReading], threading.Condition]:
    port = device.link.address[1]
    drv = MavlinkGimbalDriver(
        MavlinkGimbal(
            endpoint=f"udp:{LOOP}:{port}", signing_key_file=None if key_file is None else str(key_file)
        )
    )
    got: list[AttitudeReading] = []
    cond = threading.Condition()

    def on_attitude(r: AttitudeReading) -> None:
        with cond:
            got.append(r)
            cond.notify_all()

    def on_body(_r: AttitudeReading) -> None:
        with cond:
            cond.notify_all()

    drv.on_attitude(on_attitude)
    drv.on_body(on_body)
    drv.connect()
    return drv, got, cond


def wait_n(got: list[AttitudeReading], cond: threading.Condition, n: int) -> None:
    with cond:
        assert cond.wait_for(lambda: len(got) >= n, 5.0), f"{len(got)} attitude readings, expected {n}"


def yaw(q: np.ndarray) -> float:
    return math.degrees(euler_from_quat(q)[0])


def test_vehicle_frame_attitude_is_turned_into_the_earth_frame() -> None:
    dev = Device()
    drv, got, cond = driver_for(dev)
    try:
        dev.wait_for_driver()
        gimbal_in_vehicle = quat_from_euler(math.radians(10), 0.0, 0.0)
        dev.attitude(100, gimbal_in_vehicle, VEHICLE)  # no body attitude known yet
        wait_n(got, cond, 1)
        assert got[0].frame == "vehicle" and yaw(got[0].q) == pytest.approx(10)
        dev.body(110, quat_from_euler(math.radians(90), 0.0, 0.0))
        with cond:
            assert cond.wait_for(lambda: drv.latest_body() is not None, 5.0)
        dev.attitude(120, gimbal_in_vehicle, VEHICLE)
        wait_n(got, cond, 2)
        assert got[1].frame == "earth" and yaw(got[1].q) == pytest.approx(100)
        dev.attitude(
            130, quat_from_euler(math.radians(-30), 0.0, 0.0), mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
        )
        wait_n(got, cond, 3)
        assert got[2].frame == "earth" and yaw(got[2].q) == pytest.approx(-30)
        dev.attitude(140, np.zeros(4), VEHICLE)  # invalid: counted, not emitted
        dev.attitude(150, quat_from_euler(0.0, 0.0, 0.0), mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
        wait_n(got, cond, 4)
        assert drv.link()["invalid_attitude"] == 1
        stamps = [r.capture_ns for r in got]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    finally:
        drv.close()
        dev.link.close()


def test_wrongly_signed_and_unsigned_attitude_is_refused(tmp_path: Path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text("the right key")
    dev = Device(key=hashlib.sha256(b"another key").digest())
    drv, got, cond = driver_for(dev, key_file)
    plain = Device()
    try:
        assert drv._link is not None
        dev.link.peer = plain.link.peer = drv._link.address  # the wrong key: it cannot learn the address
        for i in range(5):
            dev.attitude(i, quat_from_euler(0.0, 0.0, 0.0), mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
        for i in range(3):
            plain.attitude(i, quat_from_euler(0.0, 0.0, 0.0), mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
        right = Device(key=hashlib.sha256(b"the right key").digest())
        right.link.peer = drv._link.address
        # Loopback delivers in send order: once this one is read, the refused ones were read before it.
        right.attitude(99, quat_from_euler(0.0, 0.0, 0.0), mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
        wait_n(got, cond, 1)
        right.link.close()
        with cond:
            cond.wait_for(
                lambda: (
                    drv.link().get("rejected_unsigned", 0) >= 3
                    and drv.link().get("rejected_bad_signature", 0) >= 5
                ),
                5.0,
            )
        link = drv.link()
        assert link["rejected_bad_signature"] == 5 and link["rejected_unsigned"] == 3
        assert len(got) == 1 and link["rx_gimbal_device_attitude_status"] == 1
    finally:
        drv.close()
        dev.link.close()
        plain.link.close()


def test_boot_clock_filters_jitter_and_stays_increasing() -> None:
    clock = BootClock()
    rng = np.random.default_rng(0)
    base = 10**18
    stamps = [clock.stamp(ms, base + ms * 1_000_000 + int(rng.exponential(3e6))) for ms in range(0, 2000, 10)]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    offsets = [s - (base + ms * 1_000_000) for s, ms in zip(stamps, range(0, 2000, 10), strict=False)]
    assert max(offsets[20:]) < 0.5e6  # within half a millisecond of the true stamp once filtered


def test_signing_keys_and_endpoints(tmp_path: Path) -> None:
    hex_key = tmp_path / "hex"
    hex_key.write_text("ab" * 32)
    assert load_signing_key(hex_key) == bytes([0xAB] * 32)
    phrase = tmp_path / "phrase"
    phrase.write_text("open sesame\n")
    assert load_signing_key(phrase) == hashlib.sha256(b"open sesame").digest()
    empty = tmp_path / "empty"
    empty.write_text("")
    with pytest.raises(ValueError, match="is empty"):
        load_signing_key(empty)
    with pytest.raises(GimbalError, match=r"should look like udp:127\.0\.0\.1:14560"):
        MavlinkGimbalDriver(MavlinkGimbal(endpoint="tcp:127.0.0.1:1")).connect()
    with pytest.raises(GimbalError, match="cannot read MAVLink signing key file"):
        MavlinkGimbalDriver(MavlinkGimbal(signing_key_file=str(tmp_path / "missing"))).connect()
