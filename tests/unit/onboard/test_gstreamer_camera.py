"""The gstreamer camera with real GStreamer pipelines (``videotestsrc``, ``x264enc``, ``jpegenc``): raw
pictures, JPEG and H.264 passed through untouched, the ground's keyframe requests and the link's bitrate
reaching the pipeline's encoder, and each bad pipeline refused with a message that names what is wrong."""

from __future__ import annotations

import sys
import threading
import time
import zlib

import cv2
import numpy as np
import pytest

from teleview.common import annexb
from teleview.common.devices import GstreamerCamera
from teleview.common.messages import FrameHeader
from teleview.ground.video_decoder import StreamDecoder
from teleview.onboard.camera.base import CameraError
from teleview.onboard.camera.factory import make_camera
from teleview.onboard.camera.frames import EncodedFrame
from teleview.onboard.camera.gstreamer import GstreamerCameraDriver
from teleview.onboard.camera.stream import CameraStream

SOURCE = "videotestsrc is-live=true pattern=ball ! video/x-raw,width={w},height={h},framerate=30/1"
H264 = (
    "x264enc name=encoder tune=zerolatency speed-preset=ultrafast key-int-max=600 bframes=0 bitrate=800 "
    "! h264parse config-interval=-1 ! video/x-h264,stream-format=byte-stream,alignment=au"
)
SINK = "appsink name=sink max-buffers=8 drop=false sync=false"


def pipeline(*middle: str, w: int = 320, h: int = 240) -> str:
    return " ! ".join([SOURCE.format(w=w, h=h), *middle, SINK])


def connected(pipe: str, **config: object) -> GstreamerCameraDriver:
    camera = make_camera("ptz", GstreamerCamera(pipeline=pipe, **config))  # type: ignore[arg-type]
    assert isinstance(camera, GstreamerCameraDriver)
    camera.connect()
    return camera


@pytest.mark.parametrize("width", [320, 322])  # 322 x 3 bytes: GStreamer pads each row to 968
def test_raw_pictures_come_as_bgr_images_with_their_capture_time(width: int) -> None:
    camera = connected(pipeline("videoconvert ! video/x-raw,format=BGR", w=width))
    try:
        frames = [camera.read() for _ in range(5)]
    finally:
        camera.disconnect()
    now = time.time_ns()
    for frame in frames:
        assert frame is not None and frame.image is not None
        assert frame.image.shape == (240, width, 3) and (frame.width, frame.height) == (width, 240)
        assert now - 2_000_000_000 < frame.capture_ns <= now
    # videotestsrc's ball moves: the pictures differ, and the rows were not sheared by the padding.
    assert frames[0].image is not None and frames[4].image is not None
    assert not np.array_equal(frames[0].image, frames[4].image)
    assert frames[0].image[:, -1].std() < 40  # the right edge is background, not the next row's start


def test_jpeg_and_h264_pass_through_untouched_and_decode() -> None:
    jpeg_camera = connected(pipeline("jpegenc quality=80 ! image/jpeg"), encoding="jpeg")
    try:
        jpeg = jpeg_camera.read()
    finally:
        jpeg_camera.disconnect()
    assert jpeg is not None and jpeg.jpeg is not None and jpeg.image is None
    assert cv2.imdecode(np.frombuffer(jpeg.jpeg, np.uint8), cv2.IMREAD_COLOR).shape == (240, 320, 3)

    camera = connected(pipeline(H264), encoding="h264")
    try:
        units = [camera.read() for _ in range(10)]
    finally:
        camera.disconnect()
    decoder = StreamDecoder("ptz", lambda _reason: None)
    for seq, unit in enumerate(units, 1):
        assert unit is not None and unit.coded is not None and unit.codec == "h264" and unit.image is None
        header = FrameHeader(
            seq=seq,
            camera="ptz",
            capture_ns=unit.capture_ns,
            publish_ns=unit.capture_ns,
            width=unit.width,
            height=unit.height,
            codec="h264",
            keyframe=annexb.is_keyframe(unit.coded, "h264"),
            crc32=zlib.crc32(unit.coded),
        )
        picture = decoder.feed(header, unit.coded, size=(320, 240))
        assert picture is not None and picture.shape == (240, 320, 3), decoder.stats()
    assert units[0] is not None and units[0].coded is not None
    assert annexb.is_keyframe(units[0].coded, "h264")  # the stream starts with SPS, PPS and an IDR


def test_a_keyframe_request_and_the_bitrate_reach_the_pipelines_encoder() -> None:
    """Through the camera stream, as the onboard service runs it: the ground asks for a keyframe and
    the next IDR comes at once, not at the encoder's 20 s interval; the link's target sets x264enc's."""
    cfg = GstreamerCamera(pipeline=pipeline(H264), encoding="h264", bitrate_mbps=0.5)
    out: list[EncodedFrame] = []
    enough, asked, keyed = threading.Event(), threading.Event(), threading.Event()
    cameras: list[GstreamerCameraDriver] = []

    def factory() -> GstreamerCameraDriver:
        camera = make_camera("ptz", cfg)
        assert isinstance(camera, GstreamerCameraDriver)
        cameras.append(camera)
        return camera

    def publish(frame: EncodedFrame) -> None:
        out.append(frame)
        if len(out) == 10:
            enough.set()
        if asked.is_set() and frame.keyframe:
            keyed.set()

    stream = CameraStream("ptz", factory, cfg, publish, nice=0)
    stream.start()
    try:
        assert enough.wait(10), stream.stats()
        asked_at = len(out)
        asked.set()
        assert stream.request_keyframe()
        keyed.wait(5)
        encoder = cameras[0]._pipeline.get_by_name("encoder")
        bitrate_kbps = encoder.get_property("bitrate")
    finally:
        stream.stop()
    assert out[0].keyframe and [f.seq for f in out] == list(range(1, len(out) + 1))
    later = [f for f in out[asked_at:] if f.keyframe]
    assert later, f"no keyframe in {len(out) - asked_at} units after the request"
    assert cameras[0].keyframes_requested == 1
    assert bitrate_kbps == 500  # bitrate_mbps 0.5, in x264enc's kbit/s


@pytest.mark.parametrize(
    ("pipe", "config", "message"),
    [
        ("videotestsrc ! nosuchelement ! appsink", {}, 'no element "nosuchelement"'),
        (pipeline("videoconvert ! video/x-raw,format=BGR"), {"encoding": "h264"}, None),
        (pipeline("jpegenc ! image/jpeg"), {"encoding": "h264"}, "delivers image/jpeg but the camera's"),
        (pipeline(H264), {"encoding": "jpeg"}, "set encoding: h264"),
        (pipeline("videoconvert ! video/x-raw,format=RGBA"), {}, "must be format=BGR"),
        (
            pipeline(H264.replace("byte-stream,alignment=au", "avc,alignment=au")),
            {"encoding": "h264"},
            "must be stream-format=byte-stream",
        ),
        (pipeline("videoconvert ! video/x-raw,format=GRAY8 ! pngenc"), {}, "delivers image/png"),
    ],
)
def test_a_pipeline_that_does_not_fit_is_refused_by_name(
    pipe: str, config: dict[str, object], message: str | None
) -> None:
    if message is None:  # raw pictures suit any encoding: the onboard service encodes them
        camera = connected(pipe, **config)
        frame = camera.read()
        camera.disconnect()
        assert frame is not None and frame.image is not None
        return
    with pytest.raises(CameraError, match=message):
        camera = connected(pipe, **config)
        try:
            camera.read()
        finally:
            camera.disconnect()


def test_a_pipeline_that_ends_is_a_camera_error_after_its_frames() -> None:
    pipe = "videotestsrc num-buffers=3 ! video/x-raw,width=64,height=48 ! videoconvert ! "
    camera = connected(pipe + "video/x-raw,format=BGR ! " + SINK)
    try:
        got = [camera.read() for _ in range(3)]
        with pytest.raises(CameraError, match="reached its end"):
            camera.read()
    finally:
        camera.disconnect()
    assert all(f is not None and f.image is not None for f in got)


def test_stop_ends_a_read_that_waits() -> None:
    camera = connected("appsrc ! video/x-raw,format=BGR,width=64,height=48 ! " + SINK)  # never delivers
    threading.Timer(0.3, camera.stop).start()
    started = time.monotonic()
    assert camera.read() is None
    assert time.monotonic() - started < 2.0
    camera.disconnect()


def test_without_gstreamers_binding_the_camera_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "gi", None)  # as on a host without PyGObject
    with pytest.raises(CameraError, match=r"pip install 'teleview\[gstreamer\]'"):
        make_camera("ptz", GstreamerCamera(pipeline=pipeline("videoconvert"))).connect()
