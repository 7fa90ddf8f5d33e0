"""One camera's H.264 or H.265 encoder (FFmpeg's libx264/libx265 through PyAV), tuned for a radio link.

No B-frames and ``zerolatency`` (each picture comes out as it goes in: no frame of delay), a keyframe
every ``gop_s`` and whenever asked for (an IDR, with the parameter sets in front: Annex B, as Foxglove's
``CompressedVideo`` wants), optionally periodic intra refresh instead of keyframes, and a bitrate with a
VBV buffer of :data:`VBV_S` seconds of the stream's most, and a target that can change while the stream
runs: libx264 takes a new one at the next picture; libx265 cannot, so an H.265 encoder is opened again
(its next picture an IDR) when the target has moved by more than :data:`HEVC_REOPEN_RATIO`, at most
every :data:`HEVC_REOPEN_S`.

The VBV is sized to the picture as well as to the bitrate (:data:`KEYFRAME_BPP`): a keyframe of a large
picture at a modest bitrate (the omni camera's 3008x1504 at 2 Mbit/s) is otherwise starved to a blur.
Each access unit carries the encoder's own measure of what it coded: the quantizer and the luma PSNR of
the reconstruction against the input (FFmpeg's encoder statistics), so a stream's quality is known where
it is made.
"""

from __future__ import annotations

import fractions
import logging
import math
import struct
import time
import typing
from dataclasses import dataclass

import av
import cv2
import numpy as np
from av.video.frame import PictureType

from teleview.common.annexb import VideoCodec
from teleview.common.devices import Preset
from teleview.common.images import Image

log = logging.getLogger("teleview.onboard.camera")

#: The rate controller's buffer, in seconds of the stream's most: how far one picture (a keyframe) may
#: overshoot the average before the encoder lowers its quality. On a link that carries just that rate, a
#: keyframe holds the pictures behind it back by at most this long. 0.1 s keeps a 1080p keyframe at 3
#: Mbit/s near 35 dB at about 45 KB, where 0.25 s let it take 70 KB (70 ms on a 1 MB/s radio, and the
#: two pictures behind it late with it) for 1 dB more (``teleview bench codec``).
VBV_S = 0.1
#: The VBV's least size, in bits per pixel of the picture: what a keyframe may take. 0.2 leaves the 1080p
#: PTZ at 4 Mbit/s as :data:`VBV_S` has it (415 against 400 kbit) and gives the omni's 3008x1504 at 2
#: Mbit/s 113 KB instead of 25 KB: 29-31 dB instead of 25 (``teleview bench codec``). On the radio the
#: large keyframe goes in paced pieces, as every large access unit does.
KEYFRAME_BPP = 0.2
#: x264's presets from quickest to most thorough, as a camera may name them.
PRESETS: tuple[str, ...] = typing.get_args(Preset)
#: FFmpeg's lambda per quantizer step (``FF_QP2LAMBDA``): the encoder statistics give the QP times this.
QP2LAMBDA = 118
#: The library's own keyframe interval when ours is in use: never, in practice (an hour at 30 fps).
NO_PERIODIC_KEYFRAME = 108_000
HEVC_REOPEN_RATIO = 1.25
HEVC_REOPEN_S = 2.0
LIBRARY = {"h264": "libx264", "hevc": "libx265"}
#: The time base of the pictures' timestamps (90 kHz, as RTP video uses).
TIME_BASE = fractions.Fraction(1, 90_000)


class EncoderError(RuntimeError):
    """The encoder cannot be opened or failed on a picture; the message says which camera and why."""


@dataclass(frozen=True)
class AccessUnit:
    """One coded picture."""

    data: bytes
    keyframe: bool
    qp: float | None = None  # the picture's quantizer, as the encoder reports it
    psnr_db: float | None = None  # the encoder's luma PSNR of the coded picture against its input


class Refinement:
    """A still camera's picture, coded again until it is good enough: then repeats (no bytes) follow.

    One keyframe cannot carry a large picture at a modest bitrate (a 3008x1504 omni at 2 Mbit/s codes to
    about 29 dB), and a still camera sends nothing new after it, so the ground would keep that picture for
    the whole of a hover. Each inter picture of the same input refines it (from 29 to 36 dB in 2 s at 15
    fps). It is refined until the encoder's PSNR of it reaches ``target_db``, or for a GOP's frames, or,
    where the encoder gives no PSNR (libx265), for :data:`FRAMES_WITHOUT_PSNR`; no periodic keyframe
    comes meanwhile (:meth:`VideoEncoder.encode`'s ``refresh``).
    """

    FRAMES_WITHOUT_PSNR = 15

    def __init__(self, target_db: float, gop_frames: int) -> None:
        self.target_db, self.gop_frames = target_db, max(1, gop_frames)
        self.frames = 0  # inter pictures of the same input since it was new (or a keyframe)
        self.done = target_db <= 0
        self.refined = 0  # pictures coded to refine one (counted for health)

    def coded(self, *, new: bool, keyframe: bool, psnr_db: float | None) -> None:
        """A picture was coded: a new input (``new``), or the same again to refine it."""
        self.frames = 0 if new or keyframe else self.frames + 1
        self.refined += 0 if new else 1
        if self.target_db <= 0:
            self.done = True
        elif psnr_db is not None:
            self.done = psnr_db >= self.target_db or self.frames >= self.gop_frames - 1
        else:
            self.done = self.frames >= min(self.FRAMES_WITHOUT_PSNR, self.gop_frames - 1)


class VideoEncoder:
    """Encodes one camera's pictures of one size. Not thread-safe: the camera's encoder thread calls it."""

    def __init__(
        self,
        codec: VideoCodec,
        width: int,
        height: int,
        *,
        fps: float,
        bitrate_bps: int,
        max_bps: int | None = None,
        gop_s: float = 2.0,
        intra_refresh: bool = False,
        name: str = "",
        threads: int = 0,
        preset: str = "ultrafast",
        keyframe_bpp: float = KEYFRAME_BPP,
    ) -> None:
        if width % 2 or height % 2:
            raise EncoderError(f"{name}: {codec} needs an even picture size, got {width}x{height}")
        if preset not in PRESETS:
            raise EncoderError(f"{name}: unknown preset {preset!r}: one of {', '.join(PRESETS)}")
        self.preset, self.keyframe_bpp = preset, keyframe_bpp
        self.codec, self.width, self.height = codec, width, height
        self.fps, self.gop_s, self.intra_refresh, self.name = fps, gop_s, intra_refresh, name
        self.threads = threads  # 0: the library's choice; 1: one thread, the same bytes every run
        self.bitrate_bps = bitrate_bps
        self.max_bps = max(bitrate_bps, max_bps or 0)
        self._opened_bps = bitrate_bps
        self._opened_at = time.monotonic()
        self._ctx = self._open(bitrate_bps)
        self._yuv = np.empty((height * 3 // 2, width), np.uint8)
        self._pts = -1
        self._since_key = 0  # pictures coded since the last keyframe
        self.reopened = 0

    def _open(self, bitrate_bps: int) -> av.VideoCodecContext:
        ctx = av.CodecContext.create(LIBRARY[self.codec], "w")
        assert isinstance(ctx, av.VideoCodecContext)
        ctx.width, ctx.height, ctx.pix_fmt = self.width, self.height, "yuv420p"
        ctx.time_base = TIME_BASE
        ctx.framerate = fractions.Fraction(round(self.fps * 1000), 1000)
        ctx.bit_rate = bitrate_bps
        # The periodic keyframe is ours (:meth:`encode`), not the library's: a still picture being refined
        # needs none. With intra refresh the library sweeps the picture over each GOP itself.
        ctx.gop_size = self.gop_frames if self.intra_refresh else NO_PERIODIC_KEYFRAME
        ctx.max_b_frames = 0
        if self.threads:
            ctx.thread_count = self.threads
        ctx.flags |= av.codec.context.Flags.psnr  # the statistics then carry the coded picture's error
        vbv = str(self.vbv_bits)
        if self.codec == "h264":
            ctx.options = {
                "preset": self.preset,
                "tune": "zerolatency",
                "maxrate": str(self.max_bps),
                "bufsize": vbv,
                "forced-idr": "1",
                **({"intra-refresh": "1"} if self.intra_refresh else {}),
            }
        else:
            params = [
                "repeat-headers=1",
                "log-level=error",
                f"vbv-maxrate={self.max_bps // 1000}",
                f"vbv-bufsize={int(vbv) // 1000}",
                *(["intra-refresh=1"] if self.intra_refresh else []),
            ]
            ctx.options = {"preset": self.preset, "tune": "zerolatency", "x265-params": ":".join(params)}
        try:
            ctx.open()
        except av.error.FFmpegError as exc:
            raise EncoderError(f"{self.name}: cannot open {LIBRARY[self.codec]}: {exc}") from exc
        return ctx

    @property
    def vbv_bits(self) -> int:
        """The rate controller's buffer: :data:`VBV_S` of the stream's most (libx264 takes a new average
        while running, not a new VBV), and at least :data:`KEYFRAME_BPP` of the picture."""
        return max(1000, int(self.max_bps * VBV_S), int(self.keyframe_bpp * self.width * self.height))

    def set_bitrate(self, bitrate_bps: int) -> None:
        """The target from the next picture on (H.265: when the encoder is next opened again)."""
        self.bitrate_bps = max(10_000, int(bitrate_bps))
        if self.codec == "h264":  # libx264 reconfigures itself when it changes between pictures
            self._ctx.bit_rate = self.bitrate_bps

    def _reopen_if_due(self) -> bool:
        """H.265: open the encoder again at the new target if it has moved far enough, long enough ago."""
        if self.codec != "hevc":
            return False
        ratio = max(self.bitrate_bps, self._opened_bps) / max(1, min(self.bitrate_bps, self._opened_bps))
        now = time.monotonic()
        if ratio <= HEVC_REOPEN_RATIO or now - self._opened_at < HEVC_REOPEN_S:
            return False
        self._ctx = self._open(self.bitrate_bps)
        self._opened_bps, self._opened_at = self.bitrate_bps, now
        self.reopened += 1
        return True

    @property
    def gop_frames(self) -> int:
        return max(1, round(self.gop_s * self.fps))

    def encode(
        self, image: Image, capture_ns: int, *, keyframe: bool = False, refresh: bool = True
    ) -> list[AccessUnit]:
        """The access units for one BGR picture of the encoder's size (one, with ``zerolatency``): a
        keyframe if asked for, and every ``gop_s`` while ``refresh`` (False for a still picture coded
        again to refine it: a keyframe would start its refinement over; a ground that joins asks)."""
        if image.shape[:2] != (self.height, self.width):
            size = f"{image.shape[1]}x{image.shape[0]}"
            raise EncoderError(f"{self.name}: picture {size} for a {self.width}x{self.height} encoder")
        reopened = self._reopen_if_due()
        cv2.cvtColor(image, cv2.COLOR_BGR2YUV_I420, dst=self._yuv)
        frame = av.VideoFrame.from_ndarray(self._yuv, format="yuv420p")
        # Timestamps from the capture time, always increasing (the encoder's rate control reads them).
        self._pts = max(self._pts + 1, capture_ns * 90 // 1_000_000)
        frame.pts = self._pts
        periodic = refresh and not self.intra_refresh and self._since_key >= self.gop_frames
        if keyframe or reopened or periodic:
            frame.pict_type = PictureType.I
        try:
            packets = self._ctx.encode(frame)
        except av.error.FFmpegError as exc:
            raise EncoderError(f"{self.name}: {LIBRARY[self.codec]} failed: {exc}") from exc
        units = [AccessUnit(bytes(p), bool(p.is_keyframe), *self._statistics(p)) for p in packets]
        self._since_key = 1 if any(u.keyframe for u in units) else self._since_key + 1
        return units

    def _statistics(self, packet: av.Packet) -> tuple[float | None, float | None]:
        """The picture's QP and luma PSNR from FFmpeg's encoder statistics (``AVPacketSideData`` of type
        quality_stats: int32 quality = QP x :data:`QP2LAMBDA`, uint8 picture type, uint8 error count, two
        reserved bytes, then the squared error of each plane as uint64), or None where there are none."""
        for side in packet.iter_sidedata():
            if side.data_type != "quality_stats":
                continue
            raw = bytes(memoryview(side))
            if len(raw) < 8:
                return None, None
            quality, _kind, errors = struct.unpack_from("<iBB", raw)
            qp = round(quality / QP2LAMBDA, 2)
            if errors < 1 or len(raw) < 16:
                return qp, None
            (sse,) = struct.unpack_from("<Q", raw, 8)
            mse = sse / (self.width * self.height)
            return qp, (99.0 if mse <= 0 else round(10 * math.log10(255 * 255 / mse), 2))
        return None, None
