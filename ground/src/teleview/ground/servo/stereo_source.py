"""``teleview stereo source``: a stereo camera as a Zenoh service, publishing each pair as one side-by-side
JPEG on ``teleview/{c}/stereo/jpeg`` (the :class:`~teleview.common.messages.FrameHeader` in the attachment,
``camera="stereo"``, width = both halves), optionally ``delay_s`` late (a vision dead time to test against).

The simulated camera renders the arm's pose from the servo state; a V4L2 camera captures at its own rate.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Sequence

import cv2
import numpy as np
import zenoh

from teleview.common import keys, messages
from teleview.common.delay_line import DelayLine
from teleview.common.service import ServiceBase
from teleview.common.session import FRAMES, publisher
from teleview.ground.servo.camera.base import StereoCamera, StereoCameraError, side_by_side
from teleview.ground.servo.camera.sim import SimStereoCamera

log = logging.getLogger("teleview.stereo")
Encoded = tuple[bytes, messages.FrameHeader]

#: How often the source's health (pairs captured and published, a failure) is published.
HEALTH_PERIOD_S = 1.0
#: A camera that stops delivering is reopened after this long, doubling up to the second figure.
RETRY_S = (0.5, 10.0)


class StereoSource(ServiceBase):
    def __init__(
        self,
        cell: str,
        camera: StereoCamera,
        *,
        delay_s: float = 0.0,
        quality: int = 90,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        zenoh_config: str | None = None,
        retry_s: tuple[float, float] = RETRY_S,
    ) -> None:
        if not 1 <= quality <= 100:
            raise ValueError(f"JPEG quality must be 1-100, got {quality}")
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
        self.retry_s = retry_s
        self._line: DelayLine[Encoded] | None = None
        self.captured = self.published = self.reconnects = 0
        self.failure: str | None = None  # the camera's last error, while it is being reopened

    def start(self) -> None:
        self.camera.connect()
        s = self.open()
        pub = publisher(s, keys.stereo(self.cell), FRAMES)

        def emit(item: Encoded) -> None:
            jpeg, header = item
            header.publish_ns = time.time_ns()
            pub.put(jpeg, attachment=messages.encode(header))
            self.published += 1

        self._line = DelayLine(self.delay_s, emit, name="stereo-delay")
        if isinstance(self.camera, SimStereoCamera):
            self.declare(s.declare_subscriber(keys.servo_state(self.cell), self._on_state))
        self.spawn(self._capture_loop, "stereo-capture")
        self.spawn(
            functools.partial(self.health_loop, HEALTH_PERIOD_S, self._publish_health), "stereo-health"
        )
        self.announce_up(f"{type(self.camera).__name__}, dead time {self.delay_s:.2f} s")

    def _publish_health(self, _tick: int) -> None:
        health = messages.Health(
            service="stereo-source",
            stamp_ns=time.time_ns(),
            commands={
                "captured": self.captured,
                "published": self.published,
                "reconnects": self.reconnects,
                "failure": self.failure or "",
            },
            peers=self.peers.health() if self.peers is not None else {},
        )
        self.publish_health(messages.encode(health))

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = messages.decode(sample.payload.to_bytes(), messages.ServoState)
        except messages.MessageError:
            return
        assert isinstance(self.camera, SimStereoCamera)
        self.camera.arm_at(np.array(state.tcp), state.stamp_ns)

    def _reopen(self, error: StereoCameraError) -> bool:
        """After the camera failed: close it, wait (doubling from ``retry_s[0]`` to ``retry_s[1]``) and
        open it again until it opens or the source stops; False if it stopped first."""
        self.failure = str(error)
        wait_s, most_s = self.retry_s
        while True:
            log.error("stereo source %s: %s; reopening in %.1f s", self.cell, self.failure, wait_s)
            self.camera.disconnect()
            if self._stop.wait(wait_s):
                return False
            try:
                self.camera.connect()
            except StereoCameraError as exc:
                self.failure = str(exc)
                wait_s = min(wait_s * 2, most_s)
                continue
            self.reconnects += 1
            self.failure = None
            log.info("stereo source %s: camera reopened (%d so far)", self.cell, self.reconnects)
            return True

    def _capture_loop(self) -> None:
        seq = 0
        while not self._stop.is_set():
            try:
                pair = self.camera.read()
            except StereoCameraError as exc:
                if self._reopen(exc):
                    continue
                return
            if pair is None:
                return
            image = side_by_side(pair.left, pair.right)
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:
                log.warning("stereo source %s: JPEG encoding failed; pair dropped", self.cell)
                continue
            seq += 1
            self.captured += 1
            header = messages.FrameHeader(
                seq=seq,
                camera="stereo",
                capture_ns=pair.capture_ns,
                publish_ns=0,
                width=image.shape[1],
                height=image.shape[0],
            )
            assert self._line is not None
            self._line.put((jpeg.tobytes(), header), pair.capture_ns)

    def close(self) -> None:
        self.request_stop()
        self.camera.stop()
        self.join_threads(5.0)  # the capture thread, before the line it feeds and the camera it reads
        if self._line is not None:
            self._line.close()
        self.camera.disconnect()
        self.close_base(detail=f"{self.captured} pairs captured, {self.published} published")
