from __future__ import annotations

import msgspec
import pytest

from teleview.common import keys, messages


def test_round_trip_keeps_every_field() -> None:
    sample = messages.AttitudeSample(
        seq=7, capture_ns=123, q=(1.0, 0.0, 0.0, 0.0), rate=(0.1, 0.2, 0.3), frame="vehicle"
    )
    assert messages.decode(messages.encode(sample), messages.AttitudeSample) == sample
    header = messages.FrameHeader(
        camera="ptz", capture_ns=1, publish_ns=2, width=1920, height=1080, focal_mm=5.0
    )
    assert messages.decode(messages.encode(header), messages.FrameHeader).schema == messages.SCHEMA


def test_other_major_version_is_refused_before_decoding() -> None:
    future = msgspec.msgpack.encode({"schema": [2, 0], "seq": 1, "capture_ns": "a string now"})
    ours = rf"{messages.SCHEMA[0]}\.{messages.SCHEMA[1]}"
    with pytest.raises(messages.SchemaMismatch, match=rf"peer speaks schema 2\.0, we speak {ours}") as info:
        messages.decode(future, messages.AttitudeSample)
    assert info.value.reason == "schema"
    newer_minor = msgspec.msgpack.encode(
        {"schema": [1, messages.SCHEMA[1] + 1], "capture_ns": 3, "q": [1, 0, 0, 0], "extra": True}
    )
    assert messages.decode(newer_minor, messages.AttitudeSample).capture_ns == 3  # minor versions add fields


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xc1\xc1", "malformed"),
        (msgspec.msgpack.encode({"schema": [1, 0], "sent_ns": 0, "mode": "sideways"}), "malformed"),
        (msgspec.msgpack.encode({"schema": [1, 0], "sent_ns": 0, "yaw": 1e300}), "malformed"),
        (msgspec.msgpack.encode([1, 2, 3]), "malformed"),
        (b"\x00" * (messages.MAX_MESSAGE_BYTES + 1), "too_large"),
    ],
)
def test_bad_payloads_name_a_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(messages.MessageError) as info:
        messages.decode(payload, messages.GimbalCommand)
    assert info.value.reason == reason


def test_keys_follow_the_design() -> None:
    assert keys.camera("uav1", "ptz") == "teleview/uav1/cam/ptz/jpeg"
    assert keys.gimbal_attitude("uav1") == "teleview/uav1/gimbal/attitude"
    assert keys.gimbal_cmd("uav1") == "teleview/uav1/gimbal/cmd"
    assert keys.clock("uav1") == "teleview/uav1/clock"
    assert keys.health("uav1", "onboard") == "teleview/uav1/health/onboard"
    with pytest.raises(ValueError, match="must be 1-64 letters"):
        keys.camera("uav/1", "ptz")


def test_camera_keys_name_the_codec_and_refuse_an_unknown_one() -> None:
    assert keys.camera("uav1", "ptz", "h264") == "teleview/uav1/cam/ptz/h264"
    assert keys.camera("uav1", "omni", "hevc") == "teleview/uav1/cam/omni/hevc"
    assert keys.keyframe_request("uav1", "ptz") == "teleview/uav1/cam/ptz/keyframe"
    with pytest.raises(ValueError, match="unknown codec 'vp9'"):
        keys.camera("uav1", "ptz", "vp9")


def test_a_header_with_an_unknown_codec_is_refused() -> None:
    raw = msgspec.msgpack.encode(
        {
            "schema": list(messages.SCHEMA),
            "camera": "ptz",
            "capture_ns": 1,
            "publish_ns": 1,
            "width": 2,
            "height": 2,
            "codec": "vp9",
        }
    )
    with pytest.raises(messages.MessageError) as info:
        messages.decode(raw, messages.FrameHeader)
    assert info.value.reason == "malformed"
