"""Encoded frames onto the radio: each with its header, whole or, on a constrained link, in pieces paced
over part of its frame interval; and the ground's side of the loop: its reception reports fit the video
to the link (:class:`~teleview.onboard.link_adapt.LinkAdapter`), its keyframe requests reach the stream."""

from __future__ import annotations

import logging
import threading
import time
import zlib
from collections import Counter
from collections.abc import Mapping

import zenoh

from teleview.common import chunks, messages
from teleview.common.devices import OnboardConfig
from teleview.onboard.camera.frames import EncodedFrame
from teleview.onboard.camera.stream import CameraStream
from teleview.onboard.link_adapt import Configured, LinkAdapter

log = logging.getLogger("teleview.onboard")
#: On a constrained link a frame's pieces go out over this share of its frame interval.
PACING_SHARE = 0.5
MAX_PIECE_SPACING_S = 0.02


def link_adapter(config: OnboardConfig) -> LinkAdapter | None:
    """The adapter for both cameras' configured settings, or None if the config says not to adapt."""
    if not config.adapt_to_link:
        return None
    return LinkAdapter(
        {
            name: Configured(
                cfg.jpeg_quality,
                cfg.scale,
                cfg.planned_fps,
                0 if cfg.encoding == "jpeg" else round(cfg.bitrate_mbps * 1e6),
            )
            for name, cfg in (("ptz", config.ptz), ("omni", config.omni))
        }
    )


class FramePublisher:
    """``publishers``: per (camera, codec); ``stop`` ends a paced frame early; ``rejected``: the service's
    count of refused input by reason."""

    def __init__(
        self,
        config: OnboardConfig,
        publishers: Mapping[tuple[str, str], zenoh.Publisher],
        streams: Mapping[str, CameraStream],
        *,
        stop: threading.Event,
        rejected: Counter[str],
    ) -> None:
        self.config, self._pub, self._streams = config, publishers, streams
        self._stop, self.rejected = stop, rejected
        self.link = link_adapter(config)

    def publish(self, frame: EncodedFrame) -> None:
        header = messages.FrameHeader(
            seq=frame.seq,
            camera=frame.camera,
            capture_ns=frame.capture_ns,
            publish_ns=time.time_ns(),
            width=frame.width,
            height=frame.height,
            codec=frame.codec,
            keyframe=frame.keyframe,
            crc32=None if frame.repeat else zlib.crc32(frame.data),
            repeat=frame.repeat,
            sim_q=frame.sim_q,
            focal_mm=frame.focal_mm,
            drops=frame.drops,
            qp=frame.qp,
            coded_psnr_db=frame.coded_psnr_db,
        )
        pub = self._pub[(frame.camera, frame.codec)]
        link = self.link
        constrained = frame.codec != "jpeg" or (link is not None and link.level > 0)
        if link is None or not link.engaged or not constrained or len(frame.data) <= chunks.CHUNK_BYTES:
            pub.put(frame.data, attachment=messages.encode(header))
            return
        # A constrained link (or a large access unit, a keyframe): the frame in pieces, spread over part of
        # its interval, so that attitude and commands pass between them rather than queue behind a whole
        # frame (teleview.common.chunks).
        pieces = chunks.split(header, frame.data)
        camera_fps = getattr(self.config, frame.camera).planned_fps
        spacing = PACING_SHARE / min(link.applied(frame.camera).max_fps, camera_fps) / len(pieces)
        for i, (piece_header, piece) in enumerate(pieces):
            if i and self._stop.wait(min(spacing, MAX_PIECE_SPACING_S)):  # the pacing rate; ends on stop
                return
            pub.put(piece, attachment=messages.encode(piece_header))

    def on_keyframe(self, camera: str, sample: zenoh.Sample) -> None:
        """The ground asks for a keyframe; the stream honours it unless it made one just now (counted)."""
        try:
            request = messages.decode(sample.payload.to_bytes(), messages.KeyframeRequest)
        except messages.MessageError as exc:
            self.rejected[f"keyframe_{exc.reason}"] += 1
            return
        stream = self._streams.get(camera)
        if stream is not None and stream.request_keyframe():
            log.debug("camera %s: keyframe requested (%s)", camera, request.reason)

    def on_feedback(self, sample: zenoh.Sample) -> None:
        try:
            report = messages.decode(sample.payload.to_bytes(), messages.LinkFeedback)
        except messages.MessageError as exc:
            self.rejected[f"feedback_{exc.reason}"] += 1
            return
        if self.link is None:
            return
        before = self.link.level
        bitrate = self.link.bitrate
        target_before = 0.0 if bitrate is None else bitrate.target_bps
        level = self.link.update(report)
        if bitrate is not None and abs(bitrate.target_bps - target_before) > 0.1 * max(target_before, 1.0):
            split = self.link.applied("ptz").bitrate_bps, self.link.applied("omni").bitrate_bps
            log.info(
                "video bitrate %.2f -> %.2f Mbit/s (ptz %.2f, omni %.2f; queueing %.0f ms)",
                target_before / 1e6,
                bitrate.target_bps / 1e6,
                split[0] / 1e6,
                split[1] / 1e6,
                self.link.queue_s * 1000,
            )
        if level != before:
            ptz = self.link.applied("ptz")
            log.info(
                "link level %d -> %d (ptz: quality %d, scale %.2f, at most %g fps; queueing %.0f ms)",
                before,
                level,
                ptz.quality,
                ptz.scale,
                ptz.max_fps,
                self.link.queue_s * 1000,
            )
