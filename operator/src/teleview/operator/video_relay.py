"""The vehicle's video to the pages that compose the view themselves (design §8): each camera's access
units whole again (never decoded here), one per binary message with its header, and the ground's
``page/*`` messages as JSON.

Newest wins by GOP: a page whose socket falls behind by more than :data:`MAX_QUEUED_UNITS` units of a
camera has what is queued of that camera dropped, and gets nothing more of it until the next keyframe
(asked for at once, at most every :data:`KEYFRAME_EVERY_S` per camera): it never gets a unit whose
predecessors it lacks. The pose is the newest only; pictures and cameras are sent as they come.
"""

from __future__ import annotations

import asyncio
import functools
import json
import struct
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Coroutine, Mapping
from dataclasses import dataclass, field

import msgspec
import zenoh

from teleview.common import chunks, keys, messages
from teleview.operator.viewer import Viewer

CAMERAS = ("ptz", "omni")
VIDEO_CODECS = ("h264", "hevc")
#: Units of one camera waiting for a page's socket before the rest of that GOP is dropped (about 1 s).
MAX_QUEUED_UNITS = 30
#: Texts waiting for a page's socket (pictures: a newer one says all an older one did).
MAX_QUEUED_TEXTS = 200
#: How often a keyframe is asked for, per vehicle and camera, whoever asks.
KEYFRAME_EVERY_S = 0.5
_PAGE_KINDS: dict[str, type[messages.Message]] = {
    "pose": messages.PagePose,
    "picture": messages.PagePicture,
    "cameras": messages.PageCameras,
}


@dataclass
class PageStream:
    """What is on its way to one composing page: units per camera (in order), texts, the newest pose."""

    units: dict[str, deque[bytes]] = field(default_factory=lambda: {c: deque() for c in CAMERAS})
    skipping: set[str] = field(default_factory=lambda: set(CAMERAS))  # until a keyframe: a new page too
    texts: deque[str] = field(default_factory=lambda: deque(maxlen=MAX_QUEUED_TEXTS))
    pose: str | None = None
    sending: bool = False
    dropped: Counter[str] = field(default_factory=Counter)


def _absent(kind: str, value: object) -> bool:
    """What the page takes as absent, left out: None and False, gains of one, and in the pose (sent at
    the attitude rate) a zero number too (no command's time, no display delay)."""
    if value is None or value is False or value == [1.0, 1.0, 1.0]:  # gains of one, where they are one
        return True
    return kind == "pose" and isinstance(value, int | float) and not isinstance(value, bool) and value == 0


def _short(value: object) -> object:
    """Numbers to a millionth (of a radian, a second, a pixel: below what a float32, all the page's GPU
    keeps, would hold of them anyway): the pose is sent at the attitude rate, and its bytes count against
    the video's. Times in integer nanoseconds stay whole."""
    if isinstance(value, float):
        return round(value, 6)
    if isinstance(value, list):
        return [_short(v) for v in value]
    return value


def unit_message(header: messages.FrameHeader, data: bytes) -> bytes:
    """One access unit for a page: 4 bytes of big-endian header length, the header as JSON (the camera,
    the codec, its number, whether it is a keyframe, and the encoder's quantizer and PSNR of it where it
    says, for the HUD), the unit."""
    head: dict[str, object] = {
        "camera": header.camera,
        "codec": header.codec,
        "seq": header.seq,
        "keyframe": header.keyframe,
    }
    if header.qp is not None:
        head["qp"] = round(header.qp, 1)
    if header.coded_psnr_db is not None:
        head["psnr"] = round(header.coded_psnr_db, 1)
    text = json.dumps(head, separators=(",", ":")).encode()
    return struct.pack(">I", len(text)) + text + data


class VideoRelay:
    """Zenoh's threads hand each whole unit and page message to the event loop (``call_soon_threadsafe``),
    which queues it for each composing page that watches the vehicle and sends it when that page's
    socket is free."""

    def __init__(self, viewers: Mapping[str, Viewer], publish_keyframe: Callable[[str, str], None]) -> None:
        """``viewers``: the server's, read as they change; ``publish_keyframe(vehicle, camera)``."""
        self.viewers = viewers
        self.streams: dict[str, PageStream] = {}
        self._publish_keyframe = publish_keyframe
        self._asked: dict[tuple[str, str], float] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._session: zenoh.Session | None = None
        self._subs: dict[tuple[str, str, str], zenoh.Subscriber[None]] = {}
        self._assemblers: dict[tuple[str, str], chunks.Assembler] = {}
        self._lock = threading.Lock()  # the assemblers, from Zenoh's threads
        self._cameras: dict[str, str] = {}  # each vehicle's newest page/cameras, for a page that joins
        self._tasks: set[asyncio.Future[None]] = set()
        self.counts: Counter[str] = Counter()

    def attach(self, loop: asyncio.AbstractEventLoop, session: zenoh.Session) -> None:
        self._loop, self._session = loop, session
        self.follow()

    # -- from Zenoh's threads --------------------------------------------------------------------------
    def _on_unit(self, vehicle: str, camera: str, codec: str, sample: zenoh.Sample) -> None:
        if sample.attachment is None or self._loop is None:
            return
        try:
            header = messages.decode(sample.attachment.to_bytes(), messages.FrameHeader)
        except messages.MessageError:
            self.counts["malformed"] += 1
            return
        if header.camera != camera or header.codec != codec:
            self.counts["malformed"] += 1
            return
        with self._lock:
            assembler = self._assemblers.setdefault((vehicle, camera), chunks.Assembler())
            try:
                whole = assembler.add(header, sample.payload.to_bytes())
            except chunks.ChunkError:
                self.counts["malformed"] += 1
                return
        if whole is None or whole[0].repeat:  # pieces to come; a repeat is only a time (page/picture)
            return
        self._loop.call_soon_threadsafe(self._unit, vehicle, whole[0], unit_message(*whole))

    def _on_page(self, vehicle: str, name: str, sample: zenoh.Sample) -> None:
        if self._loop is None:
            return
        try:
            msg = messages.decode(sample.payload.to_bytes(), _PAGE_KINDS[name])
        except messages.MessageError:
            self.counts["malformed"] += 1
            return
        fields = {
            k: _short(v)
            for k, v in msgspec.to_builtins(msg).items()
            if k not in ("schema", "seq") and not _absent(name, v)
        }
        if name != "pose":  # the pose, at the attitude rate, goes only to pages watching its vehicle anyway
            fields["vehicle"] = vehicle
        text = json.dumps({**fields, "type": name}, separators=(",", ":"))
        self._loop.call_soon_threadsafe(self._page_text, vehicle, name, text)

    # -- on the event loop ---------------------------------------------------------------------------------
    def composing(self, vehicle: str) -> list[tuple[Viewer, PageStream]]:
        return [
            (v, self.streams[v.name])
            for v in self.viewers.values()
            if v.composing and v.vehicle == vehicle and v.name in self.streams
        ]

    def _unit(self, vehicle: str, header: messages.FrameHeader, message: bytes) -> None:
        camera = header.camera
        for viewer, stream in self.composing(vehicle):
            queued = stream.units[camera]
            if camera in stream.skipping:
                if not header.keyframe:
                    continue
                stream.skipping.discard(camera)
            elif len(queued) >= MAX_QUEUED_UNITS:  # the page is behind: the rest of this GOP is dropped
                stream.dropped[camera] += len(queued) + 1
                self.counts[f"dropped_{camera}"] += len(queued) + 1
                queued.clear()
                stream.skipping.add(camera)  # until the stream's own next keyframe: a slow page asks for
                continue  # none, or every viewer and the ground would pay for the keyframes it caused
            queued.append(message)
            self._kick(viewer, stream)

    def _page_text(self, vehicle: str, name: str, text: str) -> None:
        if name == "cameras":
            self._cameras[vehicle] = text
        for viewer, stream in self.composing(vehicle):
            if name == "pose":
                stream.pose = text  # newest wins
            else:
                stream.texts.append(text)
            self._kick(viewer, stream)

    def keyframe(self, vehicle: str, camera: str) -> bool:
        """Ask ``vehicle``'s ``camera`` for a keyframe, unless one was asked for within the limit."""
        now = time.monotonic()
        if now - self._asked.get((vehicle, camera), -1e9) < KEYFRAME_EVERY_S:
            self.counts["keyframe_limited"] += 1
            return False
        self._asked[(vehicle, camera)] = now
        self._publish_keyframe(vehicle, camera)
        self.counts["keyframe_asked"] += 1
        return True

    def join(self, viewer: Viewer) -> None:
        """``viewer``'s page composes from now on (or watches another vehicle): it starts at a keyframe."""
        self.streams[viewer.name] = stream = PageStream()
        self.follow()
        if viewer.vehicle in self._cameras:
            stream.texts.append(self._cameras[viewer.vehicle])
        for camera in CAMERAS:
            self.keyframe(viewer.vehicle, camera)

    def leave(self, viewer: Viewer) -> None:
        self.streams.pop(viewer.name, None)
        self.follow()

    def _kick(self, viewer: Viewer, stream: PageStream) -> None:
        if not stream.sending:
            stream.sending = True
            self._spawn(self._send(viewer, stream))

    def _spawn(self, coroutine: Coroutine[object, object, None]) -> None:
        task = asyncio.ensure_future(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _send(self, viewer: Viewer, stream: PageStream) -> None:
        """Until nothing is left: the newest pose, then the texts, then a unit of each camera in turn."""
        try:
            while not viewer.ws.closed:
                if stream.pose is not None:
                    text, stream.pose = stream.pose, None
                    await viewer.ws.send_str(text)
                elif stream.texts:
                    await viewer.ws.send_str(stream.texts.popleft())
                elif queued := [q for q in stream.units.values() if q]:
                    for q in queued:
                        await viewer.ws.send_bytes(q.popleft())
                else:
                    break
        except (ConnectionResetError, RuntimeError):
            pass
        finally:
            stream.sending = False

    def follow(self) -> None:
        """Subscribe to the video and page keys of the vehicles that composing pages watch, and no more."""
        if self._session is None:
            return
        watched = {v.vehicle for v in self.viewers.values() if v.composing and v.name in self.streams}
        wanted = {(v, "cam", f"{c}/{codec}") for v in watched for c in CAMERAS for codec in VIDEO_CODECS}
        wanted |= {(v, "page", name) for v in watched for name in keys.PAGE}
        for source in set(self._subs) - wanted:
            self._subs.pop(source).undeclare()
        for source in sorted(wanted - set(self._subs)):
            vehicle, kind, name = source
            if kind == "cam":
                camera, codec = name.split("/")
                key = keys.camera(vehicle, camera, codec)
                handler = functools.partial(self._on_unit, vehicle, camera, codec)
            else:
                key, handler = keys.page(vehicle, name), functools.partial(self._on_page, vehicle, name)
            self._subs[source] = self._session.declare_subscriber(key, handler)

    def close(self) -> None:
        for sub in self._subs.values():
            sub.undeclare()
        self._subs.clear()
        self._session = None
