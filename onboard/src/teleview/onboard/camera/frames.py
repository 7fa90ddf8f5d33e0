"""What passes between a camera stream's threads: captured frames from capture to encoding (the newest
picture, or every access unit: :class:`FrameSlot`), and encoded frames from encoding to publishing."""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

from teleview.common import annexb
from teleview.common.devices import Codec
from teleview.onboard.camera.base import CapturedFrame


@dataclass(frozen=True)
class EncodedFrame:
    camera: str
    seq: int
    capture_ns: int
    width: int
    height: int
    data: bytes  # a JPEG, or one access unit
    focal_mm: float | None
    drops: int
    codec: Codec = "jpeg"
    keyframe: bool = True
    repeat: bool = False  # the picture of frame ``seq`` again, at a new capture time: no bytes
    sim_q: tuple[float, float, float, float] | None = None
    qp: float | None = None  # the encoder's quantizer and PSNR (dB) of the coded picture
    coded_psnr_db: float | None = None


#: How many access units a device coded itself may wait for the encoder thread (2 s at 30 fps).
CODED_BACKLOG = 60


class FrameSlot:
    """Between capture and encoding: the newest picture only (:meth:`put` reports whether it overwrote one
    never taken) — but access units a device coded itself in order, every one (each needs the ones before
    it), up to :data:`CODED_BACKLOG`; past that the oldest go, counted, and the stream waits for the device's
    next keyframe, as the ground's decoder would."""

    def __init__(self) -> None:
        self._item: CapturedFrame | None = None
        self._coded: deque[CapturedFrame] = deque()
        self._resync = False  # dropped access units: none passes until the device's next keyframe
        self._cond = threading.Condition()

    def put(self, item: CapturedFrame) -> bool:
        with self._cond:
            if item.coded is not None and item.codec is not None:
                if len(self._coded) >= CODED_BACKLOG:
                    self._coded.clear()  # what is left could not be decoded without the dropped one
                    self._resync = True
                if self._resync and not annexb.is_keyframe(item.coded, item.codec):
                    return True
                self._resync = False
                self._coded.append(item)
                self._cond.notify()
                return False
            dropped = self._item is not None
            self._item = item
            self._cond.notify()
            return dropped

    def take(self, timeout: float) -> CapturedFrame | None:
        with self._cond:
            if self._item is None and not self._coded:
                self._cond.wait(timeout)
            if self._coded:
                return self._coded.popleft()
            item, self._item = self._item, None
            return item

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()
