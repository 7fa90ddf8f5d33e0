"""``teleview stereo source``: a stereo camera as a Zenoh service, publishing each pair as one side-by-side
JPEG on ``teleview/{c}/stereo/jpeg`` (the :class:`~teleview.common.messages.FrameHeader` in the attachment,
``camera="stereo"``, width = both halves), optionally ``delay_s`` late (a vision dead time to test against).

The pairs go through the same :class:`~teleview.common.capture_stream.CaptureStream` as the onboard
cameras' frames: capture, the newest pair to the encoder, the delay line, the publisher; a camera that
stops delivering is opened again with backoff. The simulated camera renders the arm's pose from the servo
state; a V4L2 camera captures at its own rate.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

import cv2
import numpy as np
import zenoh

from teleview.cell.camera.base import StereoCamera, StereoCameraError, StereoPair, side_by_side
from teleview.cell.camera.sim import SimStereoCamera
from teleview.common import keys, messages
from teleview.common.capture_stream import CaptureStream
from teleview.common.config import replaced
from teleview.common.sections import StereoSourceConfig
from teleview.common.service import ServiceBase
from teleview.common.session import FRAMES, publisher

log = logging.getLogger("teleview.stereo")
Encoded = tuple[bytes, messages.FrameHeader]

#: How often the source's health (pairs captured and published, a failure) is published.
HEALTH_PERIOD_S = 1.0
#: A camera that stops delivering is opened again after this long, doubling up to the second figure.
RETRY_S = (0.5, 10.0)


class StereoSource(ServiceBase):
    def __init__(
        self,
        settings: StereoSourceConfig,
        camera: StereoCamera,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
        retry_s: tuple[float, float] = RETRY_S,
    ) -> None:
        """``settings``: the stereo source's section (its cell, vision delay and JPEG quality), checked by its
        own constraints; ``camera``: the driver its ``camera`` made."""
        settings = replaced(settings, name="stereo_source")
        cell, delay_s, quality = settings.cell, settings.vision_delay, settings.quality
        super().__init__(
            "stereo-source",
            cell,
            connect=connect,
            listen=listen,
            zenoh_config=zenoh_config,
            label="stereo source",
        )
        self.cell = keys.check_id(cell)
        self.camera, self.delay_s, self.quality = camera, delay_s, quality
        self._seq = 0
        self._pub: zenoh.Publisher | None = None
        self.stream: CaptureStream[StereoPair, Encoded] = CaptureStream(
            f"stereo-{cell}",
            lambda: camera,
            self._encode,
            self._emit,
            captured_ns=lambda item: item[1].capture_ns,
            errors=(StereoCameraError,),
            delay_s=delay_s,
            backoff_s=retry_s,
            log=log,
            label="stereo source",
        )

    # What the health and the tests read.
    @property
    def captured(self) -> int:
        return self.stream.captured

    @property
    def published(self) -> int:
        return self.stream.published

    @property
    def reconnects(self) -> int:
        return self.stream.reconnects

    @property
    def failure(self) -> str | None:
        """The camera's trouble while it is being opened again; None while it streams."""
        state = self.stream.state
        return None if state in ("starting", "streaming", "finished") else state

    def start(self) -> None:
        """Open the camera once here, so that one which is not there is refused (StereoCameraError)
        before the service starts; later failures are the stream's to retry."""
        self.camera.connect()
        self.camera.disconnect()
        s = self.open()
        self._pub = publisher(s, keys.stereo(self.cell), FRAMES)
        if isinstance(self.camera, SimStereoCamera):
            self.declare(s.declare_subscriber(keys.servo_state(self.cell), self._on_state))
        self.stream.start()
        self.start_health(HEALTH_PERIOD_S, self._counters)
        self.announce_up(f"{type(self.camera).__name__}, dead time {self.delay_s:.2f} s")

    def _counters(self) -> dict[str, float | int | str]:
        return {
            "captured": self.captured,
            "published": self.published,
            "reconnects": self.reconnects,
            "failure": self.failure or "",
        }

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = messages.decode(sample.payload.to_bytes(), messages.ServoState)
        except messages.MessageError:
            return
        assert isinstance(self.camera, SimStereoCamera)
        self.camera.arm_at(np.array(state.tcp), state.stamp_ns)

    def _encode(self, pair: StereoPair) -> Encoded | None:
        image = side_by_side(pair.left, pair.right)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            log.warning("stereo source %s: JPEG encoding failed; pair dropped", self.cell)
            return None
        self._seq += 1
        header = messages.FrameHeader(
            seq=self._seq,
            camera="stereo",
            capture_ns=pair.capture_ns,
            publish_ns=0,
            width=image.shape[1],
            height=image.shape[0],
        )
        return jpeg.tobytes(), header

    def _emit(self, item: Encoded) -> None:
        jpeg, header = item
        header.publish_ns = time.time_ns()
        if self._pub is not None:
            self._pub.put(jpeg, attachment=messages.encode(header))

    def close(self) -> None:
        self.request_stop()
        self.stream.stop(5.0)  # capture, encoder and delay line, before the publisher they feed
        self.camera.disconnect()
        self.close_base(detail=f"{self.captured} pairs captured, {self.published} published")
