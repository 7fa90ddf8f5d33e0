"""One camera's pipeline on the common :class:`~teleview.common.capture_stream.CaptureStream` (capture
thread, encoder thread, an optional delay line, the publisher; a camera that fails is opened again with
backoff): here the camera's coding — JPEG, or H.264/H.265 with keyframes on request — at the rate and
quality the link adapter sets.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable

import cv2
import numpy as np

from teleview.common import annexb
from teleview.common.capture_stream import CaptureStream
from teleview.common.devices import CameraConfig, Codec
from teleview.common.images import Image, as_image
from teleview.common.priority import BULK_NICE
from teleview.common.video_encoder import EncoderError, Refinement, VideoEncoder
from teleview.onboard.camera.base import Camera, CameraError, CapturedFrame
from teleview.onboard.camera.frames import EncodedFrame
from teleview.onboard.link_adapt import Applied, LinkAdapter

log = logging.getLogger("teleview.onboard.camera")


#: The fewest seconds between two keyframes made because the ground asked (more requests are counted).
KEYFRAME_MIN_INTERVAL_S = 0.25
#: How many access units a device coded itself may wait for the encoder thread (2 s at 30 fps).
CODED_BACKLOG = 60


class CameraStream(CaptureStream[CapturedFrame, EncodedFrame]):
    """Runs one camera until :meth:`stop`; hands each encoded frame to ``publish``."""

    def __init__(
        self,
        name: str,
        factory: Callable[[], Camera],
        config: CameraConfig,
        publish: Callable[[EncodedFrame], None],
        *,
        delay_s: float = 0.0,
        nice: int = BULK_NICE,
    ) -> None:
        fps = config.planned_fps
        super().__init__(
            name,
            factory,
            self._encode_next,
            publish,
            captured_ns=lambda frame: frame.capture_ns,
            errors=(CameraError,),
            delay_s=delay_s,
            delay_limit=max(2, math.ceil(delay_s * fps * 1.5) + 2),  # what that delay needs
            nice=nice,
            log=log,
        )
        self.config = config
        self._seq = 0
        self._encode_ms: deque[float] = deque(maxlen=60)
        self._last_coded: tuple[Image, bytes, int, int, Applied] | None = None
        self._encoder: VideoEncoder | None = None
        self._last_picture: tuple[Image | None, Applied] | None = None  # the picture last encoded
        self._keyframe_wanted = False
        self._refine = Refinement(config.refine_db, round(config.gop_s * fps))
        self._keyframe_forced_at = -KEYFRAME_MIN_INTERVAL_S
        self.keyframe_requests = 0
        self.keyframe_requests_limited = 0
        self.adapter: LinkAdapter | None = None  # set by a service that gets the ground's feedback
        self.skipped = 0
        self._last_encoded_at = 0.0
        self._published_at: deque[float] = deque(maxlen=512)
        self._resync = False  # access units were dropped: none passes until the device's next keyframe

    def _hand_over(self, item: CapturedFrame) -> int:
        """A picture: the newest only. An access unit a device coded itself: every one, in order (each
        needs the ones before it), up to :data:`CODED_BACKLOG`; past that the backlog goes, counted, and
        the stream waits for the device's next keyframe, as the ground's decoder would."""
        if item.coded is None or item.codec is None:
            return super()._hand_over(item)
        dropped = 0
        if len(self._captures) >= CODED_BACKLOG:  # only this thread puts: it cannot fill up meanwhile
            dropped, self._resync = self._captures.clear(), True
        if self._resync and not annexb.is_keyframe(item.coded, item.codec):
            return dropped + 1
        self._resync = False
        self._captures.put(item, limit=CODED_BACKLOG)
        return dropped

    def _encode_next(self, frame: CapturedFrame) -> EncodedFrame | None:
        """The frame coded as the link allows now; None if it is above the rate the link carries."""
        setting = self.setting()
        now = time.monotonic()
        if now - self._last_encoded_at < 1.0 / setting.max_fps - 0.002:
            self.skipped += 1
            return None
        self._last_encoded_at = now
        started = time.perf_counter()
        encoded = self._encode(frame, setting)
        self._encode_ms.append((time.perf_counter() - started) * 1e3)
        return encoded

    def setting(self) -> Applied:
        """The quality, scale, rate and bitrate to encode with: the link adapter's, or the configured ones."""
        if self.adapter is not None and self.adapter.engaged:
            return self.adapter.applied(self.name)
        bitrate = round(self.config.bitrate_mbps * 1e6)
        return Applied(0, self.config.jpeg_quality, self.config.scale, 1000.0, bitrate)

    def request_keyframe(self) -> bool:
        """The ground asks for a keyframe: the next picture is one, unless one was forced within
        :data:`KEYFRAME_MIN_INTERVAL_S` (then the request is counted as limited). True if honoured."""
        now = time.monotonic()
        with self._lock:
            self.keyframe_requests += 1
            if now - self._keyframe_forced_at < KEYFRAME_MIN_INTERVAL_S:
                self.keyframe_requests_limited += 1
                return False
            self._keyframe_forced_at = now
            self._keyframe_wanted = True
            return True

    def _encode(self, frame: CapturedFrame, setting: Applied) -> EncodedFrame | None:
        if self.config.encoding == "jpeg":
            return self._encode_jpeg(frame, setting)
        return self._encode_video(frame, setting, self.config.encoding)

    def _numbered(
        self,
        frame: CapturedFrame,
        data: bytes,
        size: tuple[int, int],
        codec: Codec,
        key: bool,
        *,
        quality: tuple[float | None, float | None] = (None, None),
    ) -> EncodedFrame:
        with self._lock:
            self._seq += 1
            seq, drops = self._seq, self.drops
        return EncodedFrame(
            self.name,
            seq,
            frame.capture_ns,
            *size,
            data,
            frame.focal_mm,
            drops,
            codec,
            key,
            sim_q=frame.sim_q,
            qp=quality[0],
            coded_psnr_db=quality[1],
        )

    def _picture(self, frame: CapturedFrame, scale: float, *, even: bool = False) -> Image | None:
        """The frame as a BGR picture at ``scale`` of its size (even sides for a video encoder)."""
        image = frame.image
        if image is None:
            assert frame.jpeg is not None
            decoded = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)
            if decoded is None:
                self.errors += 1
                return None
            image = as_image(decoded)
        width, height = max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale))
        if even:
            width, height = max(2, width - width % 2), max(2, height - height % 2)
        if (width, height) != (image.shape[1], image.shape[0]):
            image = as_image(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA))
        return image

    def _encode_video(self, frame: CapturedFrame, setting: Applied, codec: Codec) -> EncodedFrame | None:
        """One access unit: a coded frame the camera delivered in this codec passes through untouched;
        any other is encoded, a keyframe if the ground asked for one. The very picture the driver handed
        over last time again (the simulator's still camera) is coded again until refined, then sent as a
        repeat: no access unit, only the new capture time, numbered as the picture it repeats."""
        assert codec != "jpeg"
        if frame.coded is not None and frame.codec == codec:
            self._steer_device(setting)
            key = annexb.is_keyframe(frame.coded, codec)
            return self._numbered(frame, frame.coded, (frame.width, frame.height), codec, key)
        repeat = self._repeat(frame, setting, codec)
        if repeat is not None:
            return repeat
        image = self._picture(frame, setting.scale, even=True)
        if image is None:
            return None
        height, width = image.shape[:2]
        encoder = self._encoder
        if encoder is None or (encoder.width, encoder.height, encoder.codec) != (width, height, codec):
            fps = self.config.planned_fps
            try:
                encoder = self._encoder = VideoEncoder(
                    codec,
                    width,
                    height,
                    fps=fps,
                    bitrate_bps=setting.bitrate_bps,
                    max_bps=round(self.config.bitrate_mbps * 1e6),
                    gop_s=self.config.gop_s,
                    intra_refresh=self.config.intra_refresh,
                    name=self.name,
                    preset=self.config.preset,
                    keyframe_bpp=self.config.keyframe_bpp,
                )
            except EncoderError as exc:
                self.errors += 1
                self.set_state(f"failed ({exc})")
                return None
        elif setting.bitrate_bps != encoder.bitrate_bps:
            encoder.set_bitrate(setting.bitrate_bps)
        with self._lock:
            key, self._keyframe_wanted = self._keyframe_wanted, False
        last = self._last_picture
        still = last is not None and frame.image is not None and last[0] is frame.image
        new = not still or last is None or last[1] != setting  # refinement starts over at a new bitrate
        try:
            units = encoder.encode(image, frame.capture_ns, keyframe=key, refresh=not still)
        except EncoderError as exc:
            self.errors += 1
            self._encoder = None
            log.warning("camera %s: %s", self.name, exc)
            return None
        if not units:
            return None
        data = b"".join(u.data for u in units)
        keyframe = any(u.keyframe for u in units)
        quality = (units[-1].qp, units[-1].psnr_db)
        self._refine.coded(new=new, keyframe=keyframe, psnr_db=quality[1])
        self._last_picture = (frame.image, setting)
        return self._numbered(frame, data, (width, height), codec, keyframe, quality=quality)

    def _steer_device(self, setting: Applied) -> None:
        """A camera that codes its own stream gets the keyframe the ground asked for and the link's
        bitrate, if it can take them (a recording cannot: its keyframes come at its own interval)."""
        camera = self.source
        if not isinstance(camera, Camera):
            return
        with self._lock:
            key, self._keyframe_wanted = self._keyframe_wanted, False
        if key:
            camera.request_keyframe()
        if setting.bitrate_bps > 0:
            camera.set_bitrate(setting.bitrate_bps)

    def _repeat(self, frame: CapturedFrame, setting: Applied, codec: Codec) -> EncodedFrame | None:
        """A repeat of the last picture encoded, if this is that very picture, refined enough
        (:class:`Refinement`), and no keyframe is wanted."""
        last, encoder = self._last_picture, self._encoder
        if frame.image is None or last is None or last[0] is not frame.image or last[1] != setting:
            return None
        if not self._refine.done:
            return None
        if encoder is None or encoder.codec != codec:
            return None
        with self._lock:
            if self._keyframe_wanted:
                return None
            seq, drops = self._seq, self.drops
        size = (encoder.width, encoder.height)
        return EncodedFrame(
            self.name,
            seq,
            frame.capture_ns,
            *size,
            b"",
            frame.focal_mm,
            drops,
            codec,
            False,
            True,
            frame.sim_q,
        )

    def _encode_jpeg(self, frame: CapturedFrame, setting: Applied) -> EncodedFrame | None:
        scale, quality = setting.scale, setting.quality
        if frame.jpeg is not None and scale == 1.0 and setting.level == 0:
            jpeg, width, height = frame.jpeg, frame.width, frame.height  # passed through untouched
        elif (
            frame.image is not None
            and self._last_coded is not None
            and self._last_coded[0] is frame.image
            and self._last_coded[4] == setting
        ):
            # The driver handed over the very same picture again (the simulated omni camera of a still
            # body): the same bytes, without coding them again.
            _, jpeg, width, height, _ = self._last_coded
        else:
            image = self._picture(frame, scale)
            if image is None:
                return None
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                self.errors += 1
                return None
            jpeg, width, height = buf.tobytes(), image.shape[1], image.shape[0]
            if frame.image is not None:
                self._last_coded = (frame.image, jpeg, width, height, setting)
        return self._numbered(frame, jpeg, (width, height), "jpeg", True)

    def _emit(self, item: EncodedFrame) -> None:
        super()._emit(item)
        self._published_at.append(time.monotonic())

    def stats(self) -> dict[str, float | int | str]:
        now = time.monotonic()
        # list() copies in one step: the publishing thread appends while the health thread reads.
        recent = [t for t in list(self._published_at) if now - t <= 2.0]
        fps = (
            (len(recent) - 1) / (recent[-1] - recent[0])
            if len(recent) > 2 and recent[-1] > recent[0]
            else 0.0
        )
        encode = sorted(self._encode_ms)
        return {
            "state": self.state,
            "fps": round(fps, 2),
            "captured": self.captured,
            "published": self.published,
            "drops": self.drops,
            "errors": self.errors,
            "encode_ms_p50": round(encode[len(encode) // 2], 2) if encode else 0.0,
            "skipped": self.skipped,
            "refined": self._refine.refined,
            "codec": self.config.encoding,
            "keyframe_requests": self.keyframe_requests,
            "keyframe_requests_limited": self.keyframe_requests_limited,
            **{f"link_{k}": v for k, v in vars(self.setting()).items()},
        }
