"""One camera's H.264/H.265 stream on the ground: every access unit decoded in order, nothing corrupt shown.

An inter-coded picture needs the ones before it, so the decoder takes every access unit in sequence and
converts only the newest of a batch to a picture for the compositor. It is either ``decoding`` or
``waiting-keyframe``: it starts waiting (a stream joined mid-GOP), and goes back to waiting on a gap in the
frame numbers, a damaged unit (its CRC), a decode error or a picture the decoder itself marks corrupt.
While waiting it decodes nothing — the last good picture stays on display, its age growing — and asks the
onboard encoder for a keyframe (through ``request``, at most every :data:`REQUEST_INTERVAL_S`); a unit
that carries the parameter sets and an IDR picture starts it decoding again (the decoder emptied first).
FFmpeg's decoders conceal a missing reference without a word (measured: the frames after a lost one come
out unflagged), which is why the frame numbers, not the decoder, decide.
"""

from __future__ import annotations

import logging
import time
import zlib
from collections import Counter
from collections.abc import Callable

import av
import numpy as np

from teleview.common import annexb
from teleview.common.annexb import VideoCodec
from teleview.common.images import Image
from teleview.common.messages import FrameHeader

log = logging.getLogger("teleview.ground")

#: How often a stream that waits for a keyframe asks for one again.
REQUEST_INTERVAL_S = 0.5

State = str  # "waiting-keyframe" | "decoding"


class StreamDecoder:
    """Decodes one camera's access units in order. Not thread-safe: the ground's decode thread calls it.

    ``request(reason)`` is called when a keyframe is wanted (rate-limited here). ``size``, if given,
    is the (width, height) pictures are converted to (the output needs no more).
    """

    def __init__(self, camera: str, request: Callable[[str], None]) -> None:
        self.camera = camera
        self._request = request
        self.state: State = "waiting-keyframe"
        self.codec: VideoCodec | None = None
        self._ctx: av.VideoCodecContext | None = None
        self._last_seq: int | None = None
        self._shown_seq: int | None = None  # the unit whose picture decoded last
        self._last: av.VideoFrame | None = None  # its picture, as decoded (converted on demand)
        self._requested_at = -REQUEST_INTERVAL_S
        self.counts: Counter[str] = Counter()

    def feed(self, header: FrameHeader, data: bytes, *, size: tuple[int, int] | None = None) -> Image | None:
        """Decode one access unit; its picture (BGR) if ``size`` is asked for and it decoded cleanly."""
        codec = header.codec
        assert codec != "jpeg", "JPEG frames are decoded on their own"
        gap = self._last_seq is not None and header.seq != self._last_seq + 1
        self._last_seq = header.seq
        if codec != self.codec:  # joined (or the codec changed): a keyframe first, asked for if this is none
            self.state, self._ctx, self.codec = "waiting-keyframe", None, codec  # a decoder for this codec
        elif gap:
            self._wait("gap", count="gaps")
        if header.crc32 is not None and zlib.crc32(data) != header.crc32:
            self._wait("damaged", count="damaged")
            return None
        if self.state == "waiting-keyframe":
            if not (header.keyframe and annexb.is_keyframe(data, codec)):
                self.counts["skipped_waiting"] += 1
                self._ask("waiting")
                return None
            if self._ctx is None:
                self._ctx = av.CodecContext.create(codec, "r")
                # One thread: a 1080p picture decodes in a few ms, and FFmpeg's frame threads would each
                # hold pictures of their own (memory that grows with them) and delay the output.
                self._ctx.thread_count = 1
            else:  # the same decoder, emptied: a new one each time would take new threads and buffers
                self._ctx.flush_buffers()
            self.state = "decoding"
            self.counts["keyframes_taken"] += 1
            log.info("camera %s: %s stream decoding from keyframe %d", self.camera, codec, header.seq)
        return self._decode(data, size)

    def _decode(self, data: bytes, size: tuple[int, int] | None) -> Image | None:
        assert self._ctx is not None
        try:
            frames = self._ctx.decode(av.Packet(data))
        except av.error.FFmpegError as exc:
            self._wait(f"decode error ({exc})", count="decode_errors")
            return None
        if not frames:
            return None
        frame = frames[-1]
        if frame.is_corrupt:
            self._wait("corrupt picture", count="corrupt")
            return None
        self.counts["decoded"] += 1
        self._shown_seq = self._last_seq
        self._last = frame
        return None if size is None else self._convert(frame, size)

    def picture(self, seq: int, size: tuple[int, int]) -> Image | None:
        """The picture of unit ``seq`` at ``size`` (BGR), if it is the last one decoded (it was fed without
        a size: nobody needed it then)."""
        if not self.shows(seq) or self._last is None:
            return None
        return self._convert(self._last, size)

    @staticmethod
    def _convert(frame: av.VideoFrame, size: tuple[int, int]) -> Image:
        width, height = size
        if (width, height) == (frame.width, frame.height):
            return np.asarray(frame.to_ndarray(format="bgr24"), np.uint8)
        return np.asarray(frame.to_ndarray(format="bgr24", width=width, height=height), np.uint8)

    def _wait(self, reason: str, *, count: str | None) -> None:
        if count is not None:
            self.counts[count] += 1
        if self.state != "waiting-keyframe":
            log.info("camera %s: waiting for a keyframe (%s)", self.camera, reason)
        self.state = "waiting-keyframe"
        self._ask(reason)

    def _ask(self, reason: str) -> None:
        now = time.monotonic()
        if now - self._requested_at >= REQUEST_INTERVAL_S:
            self._requested_at = now
            self.counts["keyframe_requests"] += 1
            self._request(reason)

    def shows(self, seq: int) -> bool:
        """Whether the picture of unit ``seq`` is the last one decoded (a repeat of it may be shown)."""
        return self.state == "decoding" and self._last_seq == seq and self._shown_seq == seq

    def stats(self) -> dict[str, int | str]:
        return {"state": self.state, "codec": self.codec or "-", **self.counts}
