"""Camera drivers and the capture/encode pipeline, with real recordings and the simulated rig."""

from __future__ import annotations

import itertools
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.writer import Writer

from teleview.common import annexb, recording
from teleview.common.devices import GstreamerCamera, ReplayCamera, SimCamera, V4l2Camera
from teleview.common.geometry import IDENTITY_QUAT, quat_from_euler
from teleview.common.rig import RigConfig
from teleview.common.video_encoder import VideoEncoder
from teleview.onboard.camera.base import CameraError, CapturedFrame
from teleview.onboard.camera.factory import make_camera
from teleview.onboard.camera.frames import EncodedFrame
from teleview.onboard.camera.sim import SimSources
from teleview.onboard.camera.stream import CODED_BACKLOG, CameraStream
from teleview.sim.world import World


def write_recording(
    path: Path, n: int, spacing_ns: int, topic: str = "teleview/uav1/cam/ptz/jpeg"
) -> list[bytes]:
    frames = []
    with path.open("wb") as fh:
        writer = Writer(fh)
        writer.start()
        schema = writer.register_schema(
            recording.COMPRESSED_IMAGE,
            "jsonschema",
            recording.json.dumps(recording.COMPRESSED_IMAGE_SCHEMA).encode(),
        )
        channel = writer.register_channel(topic, "json", schema)
        for i in range(n):
            img = np.full((48, 64, 3), (i * 20) % 256, np.uint8)
            jpeg = cv2.imencode(".jpg", img)[1].tobytes()
            frames.append(jpeg)
            t = 10**18 + i * spacing_ns
            data = recording.compressed_image(
                capture_ns=t, jpeg=jpeg, frame_id="ptz", header={"width": 64, "height": 48}
            )
            writer.add_message(channel, log_time=t, data=data, publish_time=t)
        writer.finish()
    return frames


def test_replay_keeps_the_recorded_spacing(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    jpegs = write_recording(path, 6, 50_000_000)
    cam = make_camera("ptz", ReplayCamera(path=str(path)))
    cam.connect()
    got, times = [], []
    while (frame := cam.read()) is not None:
        got.append(frame)
        times.append(time.monotonic())
    cam.disconnect()
    assert [f.jpeg for f in got] == jpegs
    assert {(f.width, f.height) for f in got} == {(64, 48)}
    # Each frame comes no earlier than its recorded offset from the first (late ones do not shift the rest).
    offsets = [t - times[0] for t in times]
    assert all(off >= i * 0.05 - 0.002 for i, off in enumerate(offsets)), offsets
    fast = make_camera("ptz", ReplayCamera(path=str(path), realtime=False))
    fast.connect()
    t0 = time.monotonic()
    assert sum(1 for _ in iter(fast.read, None)) == 6
    assert time.monotonic() - t0 < 0.2
    missing = make_camera("ptz", ReplayCamera(path=str(tmp_path / "nope.mcap")))
    with pytest.raises(CameraError, match=r"nope\.mcap does not exist"):
        missing.connect()


def run_stream(stream: CameraStream, until: threading.Event, timeout: float = 10.0) -> None:
    stream.start()
    assert until.wait(timeout), f"camera {stream.name}: {stream.stats()}"
    stream.stop()


def test_jpeg_is_passed_through_or_downscaled(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    jpegs = write_recording(path, 5, 100_000_000)  # at a pace the encoder keeps up with, even niced
    for scale in (1.0, 0.5):
        out: list[EncodedFrame] = []
        done = threading.Event()
        cfg = ReplayCamera(path=str(path), scale=scale, encoding="jpeg")

        def publish(frame: EncodedFrame, out: list[EncodedFrame] = out, done: threading.Event = done) -> None:
            out.append(frame)
            if len(out) == 5:
                done.set()

        run_stream(CameraStream("ptz", lambda cfg=cfg: make_camera("ptz", cfg), cfg, publish), done)
        if scale == 1.0:
            assert [f.data for f in out] == jpegs  # untouched
        else:
            assert {(f.width, f.height) for f in out} == {(32, 24)}
            assert cv2.imdecode(np.frombuffer(out[0].data, np.uint8), cv2.IMREAD_COLOR).shape == (24, 32, 3)
        assert [f.seq for f in out] == [1, 2, 3, 4, 5]


def test_newest_frame_wins_and_drops_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    write_recording(path, 40, 10_000_000)
    cfg = ReplayCamera(path=str(path), encoding="jpeg")  # 40 frames over 0.4 s
    release = threading.Event()
    out: list[EncodedFrame] = []
    two = threading.Event()

    def stuck_publish(frame: EncodedFrame) -> None:
        release.wait(10)  # the link is stuck while the camera keeps capturing
        out.append(frame)
        if len(out) == 2:
            two.set()

    stream = CameraStream("ptz", lambda: make_camera("ptz", cfg), cfg, stuck_publish)
    stream.start()
    assert stream.ended.wait(10)  # the camera read the whole recording while the publisher was stuck
    release.set()
    assert two.wait(10), stream.stats()
    stream.stop()
    assert stream.captured == 40
    # Frame 1 went to the publisher and stuck; frames 2-39 were overwritten in the one-frame slot and
    # frame 40 waited there: nothing queued.
    assert stream.drops == 38
    assert [f.seq for f in out] == [1, 2] and out[1].drops == 38
    assert stream.state == "finished"


def test_access_units_a_device_coded_all_wait_in_order_and_a_backlog_resyncs_at_a_keyframe() -> None:
    cfg = ReplayCamera(path="unused.mcap", encoding="jpeg")
    stream = CameraStream("ptz", lambda: make_camera("ptz", cfg), cfg, lambda _frame: None)  # not started
    encoder = VideoEncoder("h264", 64, 48, fps=30.0, bitrate_bps=200_000)
    pictures = [np.full((48, 64, 3), 40 * i, np.uint8) for i in range(3)]
    coded = [unit.data for i, p in enumerate(pictures) for unit in encoder.encode(p, i)]
    units = [CapturedFrame(i, 64, 48, coded=data, codec="h264") for i, data in enumerate(coded)]
    assert [annexb.is_keyframe(data, "h264") for data in coded] == [True, False, False]
    assert [stream._hand_over(u) for u in units[:3]] == [0, 0, 0]  # every one kept, none dropped
    for i in range(3, CODED_BACKLOG):
        assert stream._hand_over(CapturedFrame(i, 64, 48, coded=units[1].coded, codec="h264")) == 0
    # The backlog is full: it goes (it cannot be decoded without what this would push out), and inter
    # pictures are refused until the next keyframe.
    assert stream._hand_over(units[1]) == CODED_BACKLOG + 1
    assert stream._hand_over(units[2]) == 1
    assert stream._hand_over(units[0]) == 0
    assert [u.capture_ns for u in stream._captures.take_due()] == [0]


def test_delay_line_holds_frames_back(world: World, rig: RigConfig) -> None:
    sources = SimSources(
        world=world, rig=rig, gimbal=lambda: IDENTITY_QUAT, zoom_mm=lambda: 5.0, body=lambda: IDENTITY_QUAT
    )
    cfg = SimCamera(fps=10.0, delay_s=0.3, jpeg_quality=60, scale=0.25, encoding="jpeg")
    ages: list[float] = []
    done = threading.Event()

    def publish(frame: EncodedFrame) -> None:
        ages.append((time.time_ns() - frame.capture_ns) / 1e9)
        if len(ages) == 5:
            done.set()

    run_stream(
        CameraStream("ptz", lambda: make_camera("ptz", cfg, sources=sources), cfg, publish, delay_s=0.3), done
    )
    assert min(ages) >= 0.3 and max(ages) < 0.45, ages


def test_missing_devices_name_themselves() -> None:
    with pytest.raises(CameraError, match="V4L2 device /dev/video-nope does not exist"):
        make_camera("ptz", V4l2Camera(device="/dev/video-nope")).connect()
    with pytest.raises(CameraError, match="appsink"):
        make_camera("ptz", GstreamerCamera(pipeline="videotestsrc ! fakesink")).connect()
    with pytest.raises(CameraError, match="thermal: the sim camera needs"):
        make_camera("thermal", SimCamera(), sources=None)  # type: ignore[arg-type]


def test_a_still_omni_picture_is_coded_once_and_a_moved_one_again(world: World, rig: RigConfig) -> None:
    body = [IDENTITY_QUAT]
    sources = SimSources(
        world=world, rig=rig, gimbal=lambda: IDENTITY_QUAT, zoom_mm=lambda: 5.0, body=lambda: body[0]
    )
    cfg = SimCamera(fps=20.0, jpeg_quality=60, scale=0.25, encoding="jpeg")
    out: list[EncodedFrame] = []
    done = threading.Event()

    def publish(frame: EncodedFrame) -> None:
        out.append(frame)
        if len(out) == 3:
            body[0] = quat_from_euler(0.3, 0.0, 0.0)  # the drone turns
        if len(out) == 8:
            done.set()

    run_stream(CameraStream("omni", lambda: make_camera("omni", cfg, sources=sources), cfg, publish), done)
    assert out[0].data is out[1].data is out[2].data  # the same bytes, not coded again
    assert out[-1].data != out[0].data  # the turned body's picture is new
    assert [f.seq for f in out] == list(range(1, 9))  # each is still a frame of its own
    assert {(f.width, f.height) for f in out} == {
        (round(rig.omni.camera().width * 0.25), round(rig.omni.camera().height * 0.25))
    }


def test_a_video_stream_sends_access_units_and_a_keyframe_when_asked(world: World, rig: RigConfig) -> None:
    """The default encoding: one H.264 access unit per frame, a keyframe first and then on request (not
    twice within the request interval), each numbered without a gap."""
    yaw = [0.0]

    def panning() -> np.ndarray:  # every capture a new pointing: no picture repeats the one before
        yaw[0] += 0.01
        return quat_from_euler(yaw[0], 0.0, 0.0)

    sources = SimSources(
        world=world,
        rig=rig,
        gimbal=panning,
        zoom_mm=lambda: 5.0,
        body=lambda: IDENTITY_QUAT,
    )
    cfg = SimCamera(fps=20.0, scale=0.25)  # 480x270
    assert cfg.encoding == "h264"
    out: list[EncodedFrame] = []
    done = threading.Event()
    honoured: list[bool] = []
    streams: list[CameraStream] = []

    def publish(frame: EncodedFrame) -> None:
        out.append(frame)
        if len(out) == 5:  # the ground asks, twice in a row
            honoured.extend([streams[0].request_keyframe(), streams[0].request_keyframe()])
        if len(out) == 10:
            done.set()

    streams.append(CameraStream("ptz", lambda: make_camera("ptz", cfg, sources=sources), cfg, publish))
    run_stream(streams[0], done)
    stream = streams[0]
    assert {f.codec for f in out} == {"h264"} and {(f.width, f.height) for f in out} == {(480, 270)}
    assert [f.seq for f in out] == list(range(1, len(out) + 1))
    assert all(annexb.starts_with_start_code(f.data) for f in out)
    keys_ = [f.keyframe for f in out]
    assert keys_[0] and annexb.is_keyframe(out[0].data, "h264")
    assert honoured == [True, False]  # the second request came too soon: counted, not honoured
    assert stream.keyframe_requests == 2 and stream.keyframe_requests_limited == 1
    assert keys_.index(True, 1) in (5, 6)  # the next picture encoded after the request
    assert keys_.count(True) == 2


def test_recorded_video_is_passed_through_untouched(tmp_path: Path) -> None:
    units = [bytes.fromhex("0000000167") + bytes([i]) * 40 for i in range(4)]
    path = tmp_path / "video.mcap"
    with path.open("wb") as fh:
        writer = Writer(fh)
        writer.start()
        schema = writer.register_schema(recording.COMPRESSED_VIDEO, "jsonschema", b"{}")
        channel = writer.register_channel("teleview/uav1/cam/ptz/h264", "json", schema)
        for i, unit in enumerate(units):
            data = recording.compressed_video(
                capture_ns=i * 10_000_000,
                data=unit,
                codec="h264",
                frame_id="ptz",
                header={"width": 64, "height": 48},
            )
            writer.add_message(channel, log_time=i, data=data, publish_time=i)
        writer.finish()
    out: list[EncodedFrame] = []
    done = threading.Event()
    cfg = ReplayCamera(path=str(path), realtime=False)

    def publish(frame: EncodedFrame) -> None:
        out.append(frame)
        if len(out) == len(units):
            done.set()

    run_stream(CameraStream("ptz", lambda: make_camera("ptz", cfg), cfg, publish), done)
    assert [f.data for f in out] == units and {f.codec for f in out} == {"h264"}
    as_jpeg = make_camera("ptz", ReplayCamera(path=str(path), encoding="jpeg"))
    as_jpeg.connect()
    with pytest.raises(CameraError, match="holds h264 video; replay it with encoding: h264"):
        as_jpeg.read()
    as_jpeg.disconnect()


def test_a_still_picture_is_sent_as_repeats_until_a_keyframe_is_asked_for(
    world: World, rig: RigConfig
) -> None:
    """The simulator's still camera hands over the very same picture: after its first access unit, each
    frame is a repeat (no bytes, the same number, a new capture time) — no encoder work for nothing."""
    sources = SimSources(
        world=world, rig=rig, gimbal=lambda: IDENTITY_QUAT, zoom_mm=lambda: 5.0, body=lambda: IDENTITY_QUAT
    )
    cfg = SimCamera(fps=20.0, scale=0.25)
    out: list[EncodedFrame] = []
    done = threading.Event()
    streams: list[CameraStream] = []

    def publish(frame: EncodedFrame) -> None:
        out.append(frame)
        if len(out) == 4:
            streams[0].request_keyframe()  # a ground that joins late
        if len(out) == 8:
            done.set()

    streams.append(CameraStream("ptz", lambda: make_camera("ptz", cfg, sources=sources), cfg, publish))
    run_stream(streams[0], done)
    real = [f for f in out if not f.repeat]
    assert out[0].keyframe and not out[0].repeat and out[0].data
    assert len(real) == 2 and real[1].keyframe and real[1].seq == 2  # the asked-for keyframe
    for f in out:
        if f.repeat:
            assert f.data == b"" and not f.keyframe and f.seq in (1, 2)
    stamps = [f.capture_ns for f in out]
    assert all(b > a for a, b in itertools.pairwise(stamps))  # every frame a new capture time


@pytest.mark.parametrize("refine_db", [40.0, 0.0])
def test_a_still_picture_is_refined_before_repeats(world: World, rig: RigConfig, refine_db: float) -> None:
    """A still picture that one keyframe cannot carry (960x540 at 0.3 Mbit/s) is coded again, each inter
    picture raising the encoder's PSNR of it, until it reaches ``refine_db`` or a GOP is used up; only
    then come repeats. With ``refine_db`` 0 the repeats start at once."""
    sources = SimSources(
        world=world, rig=rig, gimbal=lambda: IDENTITY_QUAT, zoom_mm=lambda: 5.0, body=lambda: IDENTITY_QUAT
    )
    cfg = SimCamera(fps=20.0, scale=0.5, bitrate_mbps=0.3, gop_s=1.0, refine_db=refine_db)
    out: list[EncodedFrame] = []
    done = threading.Event()

    def publish(frame: EncodedFrame) -> None:
        out.append(frame)
        if len(out) == 30:
            done.set()

    stream = CameraStream("ptz", lambda: make_camera("ptz", cfg, sources=sources), cfg, publish)
    run_stream(stream, done)
    coded = [f for f in out if not f.repeat]
    assert out[0].keyframe and out[0].coded_psnr_db is not None and out[0].coded_psnr_db < 40.0
    assert all(f.qp is not None for f in coded)
    if refine_db == 0.0:
        assert len(coded) == 1 and all(f.repeat for f in out[1:])
        return
    first_repeat = next(i for i, f in enumerate(out) if f.repeat)
    assert first_repeat == len(coded) and all(f.repeat for f in out[first_repeat:])  # then only repeats
    refined = coded[1:]
    assert refined and not any(f.keyframe for f in refined) and all(f.data for f in refined)
    psnr = [f.coded_psnr_db or 0.0 for f in coded]
    assert psnr[-1] > psnr[0] + 2.0, psnr
    assert psnr[-1] >= refine_db or len(coded) == round(cfg.gop_s * cfg.fps), psnr  # the target, or a GOP
