"""Pictures from what each camera's queue releases once due: every access unit decoded in order (an inter
frame needs its predecessors), JPEGs decoded at the size the output needs, and only the newest clean
picture of each camera kept for the display (:class:`~teleview.ground.shown.Shown`). One thread, off the
render thread, asleep until one of the cameras' queues has a frame due."""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from collections import Counter
from collections.abc import Callable

import cv2
import numpy as np

from teleview.common import messages
from teleview.common.handoff import take_first
from teleview.common.rig import RigConfig
from teleview.ground.compositor import Frame
from teleview.ground.frame_queue import FrameQueue, Received, to_decode
from teleview.ground.shown import CAMERAS, Picture, Shown, coded_quality
from teleview.ground.stages import FrameTimes, StageCpu
from teleview.ground.video_decoder import StreamDecoder


class Decoding:
    """The decode loops: what each camera's queue releases, decoded; the newest clean picture shown."""

    def __init__(
        self,
        rig: RigConfig,
        *,
        queues: dict[str, FrameQueue],
        shown: Shown,
        size: tuple[int, int],
        request_keyframe: Callable[[str, str], None],
        cpu: StageCpu,
        rejected: Counter[str],
    ) -> None:
        self.rig, self.queues, self.shown = rig, queues, shown
        self.size, self.cpu, self.rejected = size, cpu, rejected
        self.decoders = {cam: StreamDecoder(cam, functools.partial(request_keyframe, cam)) for cam in CAMERAS}
        #: Told what each camera's queue releases, before it is decoded (the pages: :mod:`.page_feed`).
        self.on_due: Callable[[str, list[Received]], None] = lambda _camera, _items: None
        #: Whether anything here needs the pictures now (a composite watched, the rerun viewer). While
        #: nothing does (only pages compose), every unit is still decoded, so the references stay whole,
        #: but a picture is converted for the display only once every :data:`CONVERT_EVERY_S` (for the
        #: exposure gain); the decoder keeps the newest, converted the moment it is wanted again.
        self.pictures_wanted: Callable[[], bool] = lambda: True
        self._converted_ns: dict[str, int] = dict.fromkeys(CAMERAS, 0)
        self._quality: dict[str, dict[str, float]] = {}  # each stream's newest unit's, as coded

    def loop(self, stop: threading.Event) -> None:
        """Decodes each camera's frames as they fall due, the PTZ's first, until ``stop`` (and
        :meth:`close`). One thread for both: decoding them at once would take both cores from the render
        thread and the page on a two-core station."""
        # Decoding runs at the render thread's priority: the composite is only as fresh as its frames, and
        # a decoder that yields to a display loop that is always runnable never gets the CPU. The render
        # loop keeps its own share (RenderPacer).
        cameras = list(self.queues)
        queues = [self.queues[camera] for camera in cameras]
        while not stop.is_set():
            i, items = take_first(queues)
            if i < 0:
                return
            self.on_due(cameras[i], items)
            with self.cpu.stage("decode"):
                self.decode(cameras[i], to_decode(items))

    def close(self) -> None:
        """Ends the loops (what is still queued is not decoded)."""
        for queue in self.queues.values():
            queue.close()

    def decode(self, camera: str, items: list[Received]) -> None:
        """Decode what is due, in order; show the newest picture that decoded cleanly."""
        taken = time.time_ns()
        shown = self.shown.picture(camera)
        item = items[-1]
        if shown is not None and item.capture_ns <= shown.frame.capture_ns:
            self.rejected[f"{camera}_out_of_order"] += 1
            return
        quality = None
        if item.coded:
            convert = self.pictures_wanted() or taken - self._converted_ns[camera] >= CONVERT_EVERY_S * 1e9
            decoded = self._decode_coded(camera, items, shown, taken, convert=convert)
            if decoded is None:
                return
            image, item = decoded
            quality = self._quality.get(camera)
        elif shown is not None and shown.jpeg == item.data:  # the same picture again: a new time only
            self._show_again(camera, shown, item, taken)
            return
        else:
            decoded_jpeg = self._decode_jpeg(camera, item)
            if decoded_jpeg is None:
                return
            image = decoded_jpeg
        frame = Frame(image, item.capture_ns, item.header.focal_mm, item.header.seq)
        times = frame_times(item, taken, time.time_ns())
        jpeg = None if item.coded else item.data
        self.shown.show(camera, Picture(frame, item.header, times, jpeg, quality))

    def _decode_coded(
        self, camera: str, items: list[Received], shown: Picture | None, taken: int, *, convert: bool
    ) -> tuple[np.ndarray, Received] | None:
        """Every access unit in order; the newest picture and the item it shows, or None (nothing new, or
        not ``convert``: decoded, not made a picture)."""
        decoder = self.decoders[camera]
        item = items[-1]
        units = [it for it in items if not it.header.repeat]
        for earlier in units[:-1]:  # each needed by the ones after it; no picture made of it
            decoder.feed(earlier.header, earlier.data)
        if not units:  # only repeats: the picture on display again, if it is the one they repeat
            if shown is not None and shown.frame.seq == item.header.seq and decoder.shows(item.header.seq):
                self._show_again(camera, shown, item, taken)
                return None
            at = self.decode_size(camera, item.header)
            image = decoder.picture(item.header.seq, at) if convert else None
            if image is None:
                return None
            self._converted_ns[camera] = taken
            return image, item  # the picture they repeat, decoded while nobody needed it
        last = units[-1]
        self._quality[camera] = coded_quality(last.header, len(last.data))
        size = self.decode_size(camera, last.header) if convert else None
        image = decoder.feed(last.header, last.data, size=size)
        if image is None:
            return None  # waiting for a keyframe, an error (counted), or not wanted: the last picture stays
        self._converted_ns[camera] = taken
        if item is not last and not decoder.shows(item.header.seq):
            item = last  # a repeat of another picture: not this one
        return image, item

    def _decode_jpeg(self, camera: str, item: Received) -> np.ndarray | None:
        reduced = self.decode_size(camera, item.header) != (item.header.width, item.header.height)
        flags = cv2.IMREAD_REDUCED_COLOR_2 if reduced else cv2.IMREAD_COLOR
        decoded = cv2.imdecode(np.frombuffer(item.data, np.uint8), flags)
        if decoded is None:
            self.rejected[f"{camera}_undecodable"] += 1
            return None
        return np.asarray(decoded, np.uint8)

    def _show_again(self, camera: str, shown: Picture, item: Received, taken: int) -> None:
        """The picture on display, captured again at ``item``'s time (a still camera)."""
        frame = Frame(shown.frame.image, item.capture_ns, item.header.focal_mm, item.header.seq)
        times = frame_times(item, taken, taken)
        self.shown.show(camera, dataclasses.replace(shown, frame=frame, header=item.header, times=times))

    def decode_size(self, camera: str, header: messages.FrameHeader) -> tuple[int, int]:
        """The size to decode a frame at: half the camera's where the output needs no more."""
        if camera == "omni":
            half = self.omni_reduction() == 2
        else:  # the output needs no more than half the camera's pixels
            half = header.width >= 2 * self.size[0] and header.height >= 2 * self.size[1]
        return (-(-header.width // 2), -(-header.height // 2)) if half else (header.width, header.height)

    def omni_reduction(self) -> int:
        """2 when the output's angular resolution is at most half the omni's, else 1."""
        header = self.shown.header("ptz")
        focal = self.rig.ptz.focal_min_mm if header is None or header.focal_mm is None else header.focal_mm
        out_px_per_rad = self.rig.ptz.model().focal_px(focal) * self.size[0] / self.rig.ptz.width
        omni_px_per_rad = self.rig.omni.front.fx
        return 2 if out_px_per_rad * 2 <= omni_px_per_rad else 1


#: How often a picture is made for the display while nothing needs one (the exposure gain's measurement).
CONVERT_EVERY_S = 1.0


def frame_times(item: Received, taken_ns: int, decoded_ns: int) -> FrameTimes:
    return FrameTimes(item.capture_ns, item.publish_ns, item.arrival_ns, taken_ns, decoded_ns)
