"""The picture of each camera the display composes from: what decoding shows, newest wins per camera
(a :class:`~teleview.common.handoff.Latest` each), with each stream's coded quality."""

from __future__ import annotations

from dataclasses import dataclass

from teleview.common import messages
from teleview.common.handoff import Latest
from teleview.ground.compositor import Frame
from teleview.ground.stages import FrameTimes

CAMERAS = ("ptz", "omni")


@dataclass(frozen=True)
class Picture:
    """A picture on display: its frame, header and stage times; ``jpeg``: the JPEG it was decoded from
    (to know the same picture again); ``quality``: its stream's coded quality (:func:`coded_quality`)."""

    frame: Frame
    header: messages.FrameHeader
    times: FrameTimes
    jpeg: bytes | None = None
    quality: dict[str, float] | None = None


class Shown:
    """The picture of each camera on display. Decoding shows; the display, the health and the ingest's
    out-of-order check look."""

    def __init__(self) -> None:
        self._pictures: dict[str, Latest[Picture]] = {camera: Latest() for camera in CAMERAS}

    def show(self, camera: str, picture: Picture) -> None:
        self._pictures[camera].put(picture)

    def picture(self, camera: str) -> Picture | None:
        return self._pictures[camera].peek()

    def older_than_shown(self, camera: str, capture_ns: int) -> bool:
        shown = self.picture(camera)
        return shown is not None and capture_ns <= shown.frame.capture_ns

    def header(self, camera: str) -> messages.FrameHeader | None:
        shown = self.picture(camera)
        return None if shown is None else shown.header

    def snapshot(self) -> tuple[Frame | None, Frame | None, dict[str, FrameTimes | None]]:
        """The PTZ and omni pictures and their times."""
        ptz, omni = self.picture("ptz"), self.picture("omni")
        times = {"ptz": None if ptz is None else ptz.times, "omni": None if omni is None else omni.times}
        return None if ptz is None else ptz.frame, None if omni is None else omni.frame, times

    def qualities(self) -> dict[str, dict[str, float]]:
        pictures = {camera: self.picture(camera) for camera in CAMERAS}
        return {camera: dict(p.quality) for camera, p in pictures.items() if p is not None and p.quality}


def coded_quality(header: messages.FrameHeader, size: int) -> dict[str, float]:
    """What a coded picture's header says of its quality, and its bits per pixel; a starved stream
    shows as a high QP, a low PSNR or a bpp near zero."""
    quality = {"bpp": round(8 * size / max(1, header.width * header.height), 4)}
    if header.qp is not None:
        quality["qp"] = header.qp
    if header.coded_psnr_db is not None:
        quality["psnr_db"] = header.coded_psnr_db
    return quality
