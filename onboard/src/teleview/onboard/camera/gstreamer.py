"""GStreamer pipelines (Jetson CSI cameras, hardware JPEG and H.264/H.265), read through GStreamer's own
Python binding (PyGObject's ``gi.repository.Gst``; ``pip install 'teleview[gstreamer]'`` beside the
system's GStreamer).

The pipeline ends in an ``appsink`` (the one named ``sink``, or the last one). What it delivers decides
what the onboard service does with it, by the caps of each sample:

- ``video/x-raw,format=BGR``: pictures, encoded as the camera's ``encoding`` says;
- ``image/jpeg``: passed through untouched when the camera's encoding is ``jpeg``;
- ``video/x-h264`` / ``video/x-h265`` with ``stream-format=byte-stream,alignment=au``: one access unit per
  sample, passed through untouched when the camera's encoding is that codec (``deploy/jetson``).

A coded stream in another encoding than the camera's is refused with a message saying which, rather than
decoded and coded again. For a pipeline with an encoder, the ground's keyframe requests go upstream as
GStreamer's force-key-unit event (every H.264/H.265 encoder element honours it), and the link
controller's bitrate goes to the element named ``encoder`` if it has a ``bitrate`` property
(:data:`BITRATE_UNIT` knows its unit).

Capture time: the buffer's timestamp, which a live source (``nvarguscamerasrc``, ``v4l2src``,
``videotestsrc is-live=true``) sets at capture, taken back from the pipeline's clock to this host's wall
clock; without one, the time the sample reached the appsink.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from teleview.common.annexb import VideoCodec
from teleview.common.devices import GstreamerCamera
from teleview.onboard.camera.base import Camera, CameraError, CapturedFrame

#: How long one wait for a sample lasts (a stop is seen within it).
PULL_S = 0.1
#: With no sample for this long the pipeline counts as stopped (the driver reconnects).
STALL_S = 5.0
#: The encoder elements' ``bitrate`` unit, in bit/s.
BITRATE_UNIT = {
    "x264enc": 1000,
    "x265enc": 1000,
    "vaapih264enc": 1000,
    "vaapih265enc": 1000,
    "openh264enc": 1,
    "nvv4l2h264enc": 1,
    "nvv4l2h265enc": 1,
    "nvh264enc": 1000,
    "nvh265enc": 1000,
}
CODED_CAPS: dict[str, VideoCodec] = {"video/x-h264": "h264", "video/x-h265": "hevc"}
#: A capture time taken back from the buffer's timestamp is trusted within this much before now.
MAX_PIPELINE_LATENCY_NS = 1_000_000_000


def _gst() -> Any:
    """GStreamer, initialised; a :class:`CameraError` saying what to install if it is missing."""
    try:
        import gi  # noqa: PLC0415 - only a gstreamer camera needs it

        gi.require_version("Gst", "1.0")
        gi.require_version("GstVideo", "1.0")
        from gi.repository import GLib, Gst, GstVideo  # noqa: PLC0415
    except (ImportError, ValueError) as exc:
        raise CameraError(
            "the gstreamer camera needs GStreamer's Python binding: pip install 'teleview[gstreamer]' "
            f"beside the system's GStreamer and its introspection data ({exc})"
        ) from exc
    Gst.init(None)
    return GLib, Gst, GstVideo


class GstreamerCameraDriver(Camera):
    def __init__(self, name: str, config: GstreamerCamera) -> None:
        super().__init__(name)
        self.config = config
        self._pipeline: Any = None
        self._sink: Any = None
        self._gst: Any = None
        self._stop = threading.Event()
        self._bitrate_bps = 0
        self.keyframes_requested = 0

    def connect(self) -> None:
        if "appsink" not in self.config.pipeline:
            raise CameraError(
                f"{self.name}: GStreamer pipeline must end in an appsink: {self.config.pipeline!r}"
            )
        GLib, Gst, GstVideo = _gst()
        self._gst = (Gst, GstVideo)
        try:
            pipeline = Gst.parse_launch(self.config.pipeline)
        except GLib.Error as exc:  # the message names the element or property at fault
            raise CameraError(f"{self.name}: GStreamer pipeline {self.config.pipeline!r}: {exc}") from exc
        sink = pipeline.get_by_name("sink") or self._last_appsink(pipeline)
        if sink is None:
            raise CameraError(f"{self.name}: no appsink element in {self.config.pipeline!r}")
        self._pipeline, self._sink = pipeline, sink
        if pipeline.set_state(Gst.State.PLAYING) == Gst.StateChangeReturn.FAILURE:
            error = self._bus_error() or "it did not start"
            self.disconnect()
            pipeline_text = self.config.pipeline
            raise CameraError(f"{self.name}: cannot start GStreamer pipeline {pipeline_text!r}: {error}")

    @staticmethod
    def _last_appsink(pipeline: Any) -> Any:
        """The pipeline's last appsink (elements iterate from the sinks), or None."""
        iterator = pipeline.iterate_sinks()
        while True:
            ok, element = iterator.next()
            if ok != 1:  # Gst.IteratorResult.OK
                return None
            if element.get_factory().get_name() == "appsink":
                return element

    def _bus_error(self) -> str | None:
        """The pipeline's first error or end-of-stream waiting on its bus, as a message."""
        Gst, _ = self._gst
        bus = self._pipeline.get_bus()
        msg = bus.pop_filtered(Gst.MessageType.ERROR | Gst.MessageType.EOS)
        if msg is None:
            return None
        if msg.type == Gst.MessageType.EOS:
            return "the pipeline reached its end"
        error, debug = msg.parse_error()
        return f"{msg.src.get_name()}: {error.message}" + (f" ({debug.splitlines()[0]})" if debug else "")

    def read(self) -> CapturedFrame | None:
        if self._sink is None:
            return None
        waited = 0.0
        while not self._stop.is_set():
            sample = self._sink.emit("try-pull-sample", round(PULL_S * 1e9))
            if sample is not None:
                return self._frame(sample)
            error = self._bus_error() or (
                "the pipeline reached its end" if self._sink.get_property("eos") else None
            )
            if error is not None:
                raise CameraError(f"{self.name}: GStreamer pipeline stopped: {error}")
            waited += PULL_S
            if waited >= STALL_S:
                raise CameraError(f"{self.name}: GStreamer pipeline delivered nothing for {STALL_S:g} s")
        return None

    def _frame(self, sample: Any) -> CapturedFrame:
        Gst, _ = self._gst
        buffer = sample.get_buffer()
        capture_ns = self._capture_ns(buffer)
        caps = sample.get_caps().get_structure(0)
        kind = caps.get_name()
        ok_w, width = caps.get_int("width")
        ok_h, height = caps.get_int("height")
        ok, info = buffer.map(Gst.MapFlags.READ)
        if not ok:
            raise CameraError(f"{self.name}: a GStreamer buffer could not be read")
        try:
            data = bytes(info.data)
        finally:
            buffer.unmap(info)
        if not (ok_w and ok_h):
            raise CameraError(f"{self.name}: the pipeline's caps have no picture size: {caps.to_string()}")
        if kind == "video/x-raw":
            return CapturedFrame(capture_ns, width, height, image=self._picture(caps, data, width, height))
        if kind == "image/jpeg":
            self._check_encoding("jpeg", kind)
            return CapturedFrame(capture_ns, width, height, jpeg=data)
        codec = CODED_CAPS.get(kind)
        if codec is None:
            raise CameraError(
                f"{self.name}: the pipeline delivers {kind}; end it in video/x-raw,format=BGR, image/jpeg, "
                "video/x-h264 or video/x-h265"
            )
        self._check_encoding(codec, kind)
        if (caps.get_string("stream-format"), caps.get_string("alignment")) != ("byte-stream", "au"):
            raise CameraError(
                f"{self.name}: {kind} must be stream-format=byte-stream,alignment=au (one Annex B access "
                "unit a sample; put h264parse/h265parse and those caps before the appsink): "
                f"{caps.to_string()}"
            )
        return CapturedFrame(capture_ns, width, height, coded=data, codec=codec)

    def _picture(self, caps: Any, data: bytes, width: int, height: int) -> np.ndarray:
        if caps.get_string("format") != "BGR":
            raise CameraError(
                f"{self.name}: raw video must be format=BGR (put videoconvert ! video/x-raw,format=BGR "
                f"before the appsink): {caps.to_string()}"
            )
        stride = len(data) // height if height else 0
        if stride < width * 3:
            raise CameraError(f"{self.name}: a {width}x{height} BGR buffer of {len(data)} bytes is short")
        rows = np.frombuffer(data, np.uint8, count=stride * height).reshape(height, stride)
        return np.ascontiguousarray(rows[:, : width * 3].reshape(height, width, 3))

    def _check_encoding(self, codec: str, kind: str) -> None:
        if self.config.encoding != codec:
            raise CameraError(
                f"{self.name}: the pipeline delivers {kind} but the camera's encoding is "
                f"{self.config.encoding}: set encoding: {codec}, or end the pipeline in raw video"
            )

    def _capture_ns(self, buffer: Any) -> int:
        """The buffer's timestamp on this host's wall clock, or now."""
        now_ns = time.time_ns()
        Gst, _ = self._gst
        clock = self._pipeline.get_clock()
        if clock is None or buffer.pts == Gst.CLOCK_TIME_NONE:
            return now_ns
        running_now = clock.get_time() - self._pipeline.get_base_time()
        behind = running_now - buffer.pts
        return now_ns - behind if 0 <= behind <= MAX_PIPELINE_LATENCY_NS else now_ns

    def request_keyframe(self) -> bool:
        """Ask the pipeline's encoder for a keyframe now (GStreamer's upstream force-key-unit event)."""
        if self._sink is None:
            return False
        Gst, GstVideo = self._gst
        event = GstVideo.video_event_new_upstream_force_key_unit(Gst.CLOCK_TIME_NONE, True, 0)
        sent = bool(self._sink.send_event(event))
        self.keyframes_requested += int(sent)
        return sent

    def set_bitrate(self, bitrate_bps: int) -> bool:
        """The link controller's target to the element named ``encoder``, in its own unit."""
        encoder = None if self._pipeline is None else self._pipeline.get_by_name("encoder")
        if encoder is None or encoder.find_property("bitrate") is None:
            return False
        unit = BITRATE_UNIT.get(encoder.get_factory().get_name(), 1000)
        if bitrate_bps != self._bitrate_bps:
            encoder.set_property("bitrate", max(1, round(bitrate_bps / unit)))
            self._bitrate_bps = bitrate_bps
        return True

    def stop(self) -> None:
        self._stop.set()

    def disconnect(self) -> None:
        if self._pipeline is not None:
            Gst, _ = self._gst
            self._pipeline.set_state(Gst.State.NULL)
        self._pipeline = self._sink = None
