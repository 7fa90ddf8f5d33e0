"""Frames of one camera from an MCAP recording: ``foxglove.CompressedImage`` (JPEG) or
``foxglove.CompressedVideo`` (H.264/H.265 access units, passed through untouched to a stream of the same
encoding; its keyframes are the recording's, so a ground that joins waits for the next one).

Frames keep their recorded spacing (``realtime``) or come as fast as they are read. Capture time: the
replay instant on this host's clock, so a replayed stream looks live to the ground; the recorded
capture time is kept in the frame only for the spacing.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from mcap.exceptions import McapError

from teleview.common.devices import ReplayCamera
from teleview.common.keys import CODECS
from teleview.common.recording import COMPRESSED_IMAGE, COMPRESSED_VIDEO, read_compressed_image, read_messages
from teleview.onboard.camera.base import Camera, CameraError, CapturedFrame


class ReplayCameraDriver(Camera):
    def __init__(self, name: str, config: ReplayCamera) -> None:
        super().__init__(name)
        self.config = config
        self.stream_codec = config.encoding
        self._file: IO[bytes] | None = None
        self._messages: Iterator[tuple[int, bytes, dict[str, Any], str]] | None = None
        self._stop = threading.Event()
        self._first_recorded: int | None = None
        self._first_wall = 0.0

    def _iter(self) -> Iterator[tuple[int, bytes, dict[str, Any], str]]:
        """(recorded capture ns, data, teleview header, codec) of each of this camera's frames."""
        assert self._file is not None
        ours = tuple(f"/cam/{self.name}/{codec}" for codec in CODECS)
        try:  # a recording cut by a crash plays up to the cut
            for schema, channel, message in read_messages(self.config.path):
                if schema is None or schema.name not in (COMPRESSED_IMAGE, COMPRESSED_VIDEO):
                    continue
                if channel.topic == self.config.topic or (
                    not self.config.topic and channel.topic.endswith(ours)
                ):
                    stamp, data, header = read_compressed_image(message.data)
                    yield stamp, data, header, channel.topic.rsplit("/", 1)[1]
        except (McapError, ValueError, KeyError) as exc:
            raise CameraError(f"{self.name}: recording {self.config.path} is unreadable: {exc}") from exc

    def connect(self) -> None:
        path = Path(self.config.path)
        if not path.is_file():
            raise CameraError(f"{self.name}: recording {path} does not exist")
        self._file = path.open("rb")
        self._messages = self._iter()
        self._first_recorded = None
        self._stop.clear()

    def stop(self) -> None:
        self._stop.set()

    def read(self) -> CapturedFrame | None:
        if self._messages is None:
            return None
        item = next(self._messages, None)
        if item is None:
            if not self.config.loop or self._first_recorded is None:
                return None
            self.disconnect()
            self.connect()
            return self.read()
        recorded_ns, jpeg, header, codec = item
        if self._first_recorded is None:
            self._first_recorded, self._first_wall = recorded_ns, time.monotonic()
        elif self.config.realtime:
            due = self._first_wall + (recorded_ns - self._first_recorded) / 1e9
            if self._stop.wait(max(0.0, due - time.monotonic())):  # keeps the recorded spacing
                return None
        width, height = int(header.get("width", 0)), int(header.get("height", 0))
        focal = header.get("focal_mm")
        focal_mm = None if focal is None else float(focal)
        if codec in ("h264", "hevc"):
            if self.stream_codec != codec:
                raise CameraError(
                    f"{self.name}: recording {self.config.path} holds {codec} video; "
                    f"replay it with encoding: {codec}"
                )
            return CapturedFrame(time.time_ns(), width, height, focal_mm=focal_mm, coded=jpeg, codec=codec)  # type: ignore[arg-type]
        if not (width and height):  # an older recording without the header: look at the JPEG once
            decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8)
            if decoded is None:
                raise CameraError(
                    f"{self.name}: recording {self.config.path} holds a frame that is not a JPEG"
                )
            height, width = decoded.shape[0] * 8, decoded.shape[1] * 8
        return CapturedFrame(time.time_ns(), width, height, jpeg=jpeg, focal_mm=focal_mm)

    def disconnect(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        self._messages = None
