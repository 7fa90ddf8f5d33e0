"""The picture of each camera the display composes from: what decoding hands the display, newest wins
per camera (:class:`Shown`), with each stream's coded quality."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from teleview.common import messages
from teleview.ground.composite import Frame
from teleview.ground.stages import FrameTimes

CAMERAS = ("ptz", "omni")


@dataclass
class Shown:
    """The picture of each camera the display composes from, with its header and stage times. Thread-safe."""

    frames: dict[str, Frame | None] = field(default_factory=lambda: dict.fromkeys(CAMERAS))
    headers: dict[str, messages.FrameHeader | None] = field(default_factory=lambda: dict.fromkeys(CAMERAS))
    times: dict[str, FrameTimes | None] = field(default_factory=lambda: dict.fromkeys(CAMERAS))
    jpegs: dict[str, bytes] = field(default_factory=dict)
    #: Each stream's last coded picture as its encoder saw it (:func:`coded_quality`).
    quality: dict[str, dict[str, float]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def older_than_shown(self, camera: str, capture_ns: int) -> bool:
        with self.lock:
            shown = self.frames[camera]
        return shown is not None and capture_ns <= shown.capture_ns

    def current(self, camera: str) -> tuple[Frame | None, bytes | None]:
        with self.lock:
            return self.frames[camera], self.jpegs.get(camera)

    def coded(self, camera: str, header: messages.FrameHeader, size: int) -> None:
        """A picture of ``camera`` was decoded from an access unit of ``size`` bytes."""
        with self.lock:
            self.quality[camera] = coded_quality(header, size)

    def qualities(self) -> dict[str, dict[str, float]]:
        with self.lock:
            return {camera: dict(q) for camera, q in self.quality.items()}

    def snapshot(self) -> tuple[Frame | None, Frame | None, dict[str, FrameTimes | None]]:
        """The PTZ and omni pictures and their times, as one consistent set."""
        with self.lock:
            return self.frames["ptz"], self.frames["omni"], dict(self.times)

    def header(self, camera: str) -> messages.FrameHeader | None:
        with self.lock:
            return self.headers[camera]

    def show(
        self, camera: str, frame: Frame, header: messages.FrameHeader, times: FrameTimes, data: bytes | None
    ) -> None:
        """``data``: the JPEG shown (to know the same picture again), or None to keep the one recorded."""
        with self.lock:
            self.frames[camera], self.headers[camera], self.times[camera] = frame, header, times
            if data is not None:
                self.jpegs[camera] = data


def coded_quality(header: messages.FrameHeader, size: int) -> dict[str, float]:
    """What a coded picture's header says of its quality, and its bits per pixel; a starved stream
    shows as a high QP, a low PSNR or a bpp near zero."""
    quality = {"bpp": round(8 * size / max(1, header.width * header.height), 4)}
    if header.qp is not None:
        quality["qp"] = header.qp
    if header.coded_psnr_db is not None:
        quality["psnr_db"] = header.coded_psnr_db
    return quality
