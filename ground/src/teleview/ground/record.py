"""Recording every teleview key of a vehicle to MCAP, and replaying a recording onto Zenoh.

See :mod:`teleview.common.recording` for the layout. The recorder writes from Zenoh's callback threads
under one lock; the MCAP writer chunks and compresses (zstd) with CRCs on.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter
from pathlib import Path
from typing import IO, Any

import msgspec
import zenoh
from mcap.writer import Writer

from teleview.common import chunks, keys, messages, recording
from teleview.common.recording import b64, stamp, unb64

log = logging.getLogger("teleview.record")


#: The longest a received message waits in the writer's open chunk before it is in the file (s).
FLUSH_S = 0.5
#: The keys whose payloads are camera frames (and may come in pieces).
FRAME_SUFFIXES = ("/jpeg", "/h264", "/hevc")


def _schema_for(key: str) -> str:
    if key.endswith("/jpeg") or "/view/" in key:
        return recording.COMPRESSED_IMAGE
    if key.endswith(("/h264", "/hevc")):
        return recording.COMPRESSED_VIDEO
    if key.endswith("/attitude"):
        return recording.FRAME_TRANSFORM
    return "teleview.Message"


def encode_sample(key: str, payload: bytes, attachment: bytes | None) -> tuple[str, bytes, int]:
    """(schema name, JSON message, publish time ns) for one Zenoh sample."""
    kind = _schema_for(key)
    if kind in (recording.COMPRESSED_IMAGE, recording.COMPRESSED_VIDEO):
        header: dict[str, Any] = {}
        capture_ns = time.time_ns()
        if attachment is not None:
            try:
                header = msgspec.msgpack.decode(attachment)
                capture_ns = int(header.get("capture_ns") or header.get("display_ns") or capture_ns)
            except (msgspec.DecodeError, TypeError, ValueError):
                header = {}
        if kind == recording.COMPRESSED_VIDEO:
            codec = key.rsplit("/", 1)[1]
            coded = recording.compressed_video(
                capture_ns=capture_ns, data=payload, codec=codec, frame_id=key, header=header
            )
        else:
            coded = recording.compressed_image(
                capture_ns=capture_ns, jpeg=payload, frame_id=key, header=header
            )
        message = json.loads(coded)
        message["teleview_attachment"] = b64(attachment)
        return kind, json.dumps(message).encode(), capture_ns
    if kind == recording.FRAME_TRANSFORM:
        try:
            sample = messages.decode(payload, messages.AttitudeSample)
            w, x, y, z = sample.q
            capture_ns = sample.capture_ns
            body: dict[str, Any] = {
                "timestamp": stamp(capture_ns),
                "parent_frame_id": "world" if sample.frame == "earth" else "vehicle",
                "child_frame_id": "body" if key.endswith("body/attitude") else "gimbal",
                "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                "rotation": {"x": x, "y": y, "z": z, "w": w},  # Foxglove's order
                "rate": list(sample.rate),
                "seq": sample.seq,
            }
        except messages.MessageError:
            capture_ns, body = time.time_ns(), {"timestamp": stamp(time.time_ns()), "invalid": True}
        body["teleview_payload"] = b64(payload)
        body["teleview_attachment"] = b64(attachment)
        return kind, json.dumps(body).encode(), capture_ns
    try:
        decoded: Any = msgspec.msgpack.decode(payload)
    except msgspec.DecodeError:
        decoded = None
    now = time.time_ns()
    body = {"message": decoded, "teleview_payload": b64(payload), "teleview_attachment": b64(attachment)}
    return kind, json.dumps(body, default=str).encode(), now


class Recorder:
    """Writes every sample under ``teleview/{vehicle}/**`` to ``path`` until :meth:`close`."""

    def __init__(
        self, session: zenoh.Session, *, vehicle: str, path: str | Path, overwrite: bool = False
    ) -> None:
        self.path = Path(path)
        try:
            self._file: IO[bytes] = self.path.open("wb" if overwrite else "xb")
        except FileExistsError:
            raise ValueError(f"recording {self.path} exists; it is not overwritten") from None
        except OSError as exc:
            raise ValueError(f"cannot write recording {self.path}: {exc.strerror or exc}") from exc
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="teleview")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self._closed = False
        self._assemblers: dict[str, chunks.Assembler] = {}
        self._sub = session.declare_subscriber(keys.everything(vehicle), self._on_sample)
        self._stop_flushing = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="record-flush", daemon=True)
        self._flusher.start()

    def _flush_loop(self) -> None:
        """The chunk being filled goes to the file at least every :data:`FLUSH_S`: a crash (SIGKILL, power
        aside) loses at most that much of the recording, which :func:`recording.read_messages` reads."""
        while not self._stop_flushing.wait(FLUSH_S):
            with self._lock:
                if self._closed:
                    return
                self._writer.flush()

    def _channel(self, key: str, schema: str) -> int:
        if key not in self._channels:
            if schema not in self._schemas:
                body = {
                    recording.COMPRESSED_IMAGE: recording.COMPRESSED_IMAGE_SCHEMA,
                    recording.COMPRESSED_VIDEO: recording.COMPRESSED_VIDEO_SCHEMA,
                    recording.FRAME_TRANSFORM: recording.FRAME_TRANSFORM_SCHEMA,
                }.get(schema, recording.JSON_SCHEMA)
                self._schemas[schema] = self._writer.register_schema(
                    schema, "jsonschema", json.dumps(body).encode()
                )
            self._channels[key] = self._writer.register_channel(key, "json", self._schemas[schema])
        return self._channels[key]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        arrival = time.time_ns()
        key = str(sample.key_expr)
        attachment = None if sample.attachment is None else sample.attachment.to_bytes()
        payload = sample.payload.to_bytes()
        if key.endswith(FRAME_SUFFIXES) and attachment is not None:
            whole = self._whole_frame(key, attachment, payload)
            if whole is None:
                return  # a piece of a frame still being put together
            attachment, payload = whole
        schema, data, publish = encode_sample(key, payload, attachment)
        with self._lock:
            if self._closed:
                return
            self._writer.add_message(
                self._channel(key, schema), log_time=arrival, data=data, publish_time=publish
            )
            self.counts[key] += 1

    def _whole_frame(self, key: str, attachment: bytes, payload: bytes) -> tuple[bytes, bytes] | None:
        """A frame sent in pieces is recorded once, whole (as Foxglove expects an image or access unit)."""
        try:
            header = messages.decode(attachment, messages.FrameHeader)
        except messages.MessageError:
            return attachment, payload  # recorded as it came
        if header.chunks == 1:
            return attachment, payload
        with self._lock:
            assembler = self._assemblers.setdefault(key, chunks.Assembler())
            try:
                whole = assembler.add(header, payload)
            except chunks.ChunkError:
                return attachment, payload
        return None if whole is None else (messages.encode(whole[0]), whole[1])

    def close(self) -> None:
        self._sub.undeclare()
        self._stop_flushing.set()
        self._flusher.join()
        with self._lock:
            self._closed = True
            self._writer.finish()
            self._file.close()
        log.info(
            "recorded %d messages on %d keys to %s", sum(self.counts.values()), len(self.counts), self.path
        )


def recorded_bytes(data: bytes) -> tuple[bytes, bytes | None]:
    """The Zenoh payload and attachment that a recorded message carried."""
    message = json.loads(data)
    payload = unb64(message.get("teleview_payload"))
    if payload is None:  # a CompressedImage or CompressedVideo: the picture is the payload
        payload = unb64(message.get("data")) or b""
    return payload, unb64(message.get("teleview_attachment"))


def _replay_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A recording is replayed whole: a slow subscriber holds the replay back rather than losing messages
    (the live frames' DROP is for a link that must stay current, not for a file)."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


def replay(
    path: str | Path,
    session: zenoh.Session,
    *,
    speed: float = 1.0,
    stop: threading.Event,
    wait_for_subscribers_s: float = 5.0,
) -> Counter[str]:
    """Publish a recording's messages on their keys with the recorded spacing (divided by ``speed``; 0 is as
    fast as possible), once a subscriber matches one of them (or after ``wait_for_subscribers_s``).
    Returns the count per key."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"recording {p} does not exist")
    counts: Counter[str] = Counter()
    publishers: dict[str, zenoh.Publisher] = {}
    matched = threading.Event()

    def on_matching(status: zenoh.MatchingStatus) -> None:
        if status.matching:
            matched.set()

    listeners = []
    topics = dict.fromkeys(channel.topic for _, channel, _ in recording.read_messages(p))
    for topic in topics:
        pub = publishers[topic] = _replay_publisher(session, topic)
        listeners.append(pub.declare_matching_listener(on_matching))
    matched.wait(wait_for_subscribers_s)
    first: int | None = None
    start = time.monotonic()
    read = recording.Recorded(p)
    for _, channel, message in recording.read_messages(p, read):
        if first is None:
            first = message.log_time
        if speed > 0:
            due = start + (message.log_time - first) / 1e9 / speed
            if stop.wait(max(0.0, due - time.monotonic())):  # keeps the recorded timing
                break
        elif stop.is_set():
            break
        payload, attachment = recorded_bytes(message.data)
        if channel.topic not in publishers:
            publishers[channel.topic] = _replay_publisher(session, channel.topic)
        publishers[channel.topic].put(payload, attachment=attachment)
        counts[channel.topic] += 1
    if read.cut:
        log.warning(
            "%s ends without its footer (a recording cut short): replayed the %d messages before the cut",
            p,
            read.messages,
        )
    for listener in listeners:
        listener.undeclare()
    for pub in publishers.values():
        pub.undeclare()
    return counts
