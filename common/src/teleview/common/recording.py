"""How teleview stores its traffic in MCAP, so Foxglove opens it and ``teleview replay`` restores it exactly.

JPEG frames and composites are ``foxglove.CompressedImage``, H.264/H.265 frames
``foxglove.CompressedVideo`` (one access unit per message, Annex B, as Foxglove plays it), attitudes
``foxglove.FrameTransform``, everything else JSON, all in Foxglove's JSON encoding (bytes as base64).
Each message also keeps what went over Zenoh: the attachment (``teleview_attachment``) and, where the
Foxglove fields do not hold the payload itself, the payload (``teleview_payload``), both base64;
Foxglove ignores the extra fields.

The recorder flushes a chunk at least every second, so a crash loses at most that; :func:`read_messages`
reads a recording that a crash cut short.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

#: Foxglove's time: seconds and nanoseconds.
TIME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
COMPRESSED_IMAGE = "foxglove.CompressedImage"
COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    "title": COMPRESSED_IMAGE,
    "type": "object",
    "properties": {
        "timestamp": TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}


def compressed_image(
    *, capture_ns: int, jpeg: bytes, frame_id: str, header: dict[str, Any] | None = None
) -> bytes:
    """One ``foxglove.CompressedImage`` message (JSON bytes)."""
    message: dict[str, Any] = {
        "timestamp": {"sec": capture_ns // 1_000_000_000, "nsec": capture_ns % 1_000_000_000},
        "frame_id": frame_id,
        "format": "jpeg",
        "data": base64.b64encode(jpeg).decode("ascii"),
    }
    if header is not None:
        message["teleview_header"] = header
    return json.dumps(message).encode()


def read_compressed_image(data: bytes) -> tuple[int, bytes, dict[str, Any]]:
    """(capture_ns, jpeg, teleview header or {}) of a message written by :func:`compressed_image`."""
    message = json.loads(data)
    stamp = message["timestamp"]
    return (
        int(stamp["sec"]) * 1_000_000_000 + int(stamp["nsec"]),
        base64.b64decode(message["data"]),
        dict(message.get("teleview_header") or {}),
    )


COMPRESSED_VIDEO = "foxglove.CompressedVideo"
COMPRESSED_VIDEO_SCHEMA: dict[str, Any] = {
    **COMPRESSED_IMAGE_SCHEMA,
    "title": COMPRESSED_VIDEO,
}
#: Foxglove's name for each codec teleview sends.
VIDEO_FORMAT = {"h264": "h264", "hevc": "h265"}


def compressed_video(
    *, capture_ns: int, data: bytes, codec: str, frame_id: str, header: dict[str, Any] | None = None
) -> bytes:
    """One ``foxglove.CompressedVideo`` message (JSON bytes): one access unit of ``codec``."""
    message = json.loads(compressed_image(capture_ns=capture_ns, jpeg=data, frame_id=frame_id, header=header))
    message["format"] = VIDEO_FORMAT[codec]
    return json.dumps(message).encode()


#: Reading a CompressedVideo message is reading a CompressedImage one: the same fields.
read_compressed_video = read_compressed_image

FRAME_TRANSFORM = "foxglove.FrameTransform"
FRAME_TRANSFORM_SCHEMA: dict[str, Any] = {
    "title": FRAME_TRANSFORM,
    "type": "object",
    "properties": {
        "timestamp": TIME_SCHEMA,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": {"type": "object"},
        "rotation": {"type": "object"},
    },
}
JSON_SCHEMA: dict[str, Any] = {"type": "object"}


def b64(data: bytes | None) -> str | None:
    return None if data is None else base64.b64encode(data).decode("ascii")


def unb64(text: str | None) -> bytes | None:
    return None if text is None else base64.b64decode(text)


def stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


@dataclass
class Recorded:
    """A recording read from its start to its end, or to where a crash cut it (``cut``: no footer;
    every chunk whole before the cut is read)."""

    path: Path
    cut: bool = False
    messages: int = 0


def read_messages(
    path: str | Path, recorded: Recorded | None = None
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Every message of a recording in the order it was written, with its channel and schema, through the
    ``mcap`` library's own stream reader: a file cut by SIGKILL (no summary, no footer, a last chunk half
    written) yields every chunk written whole before the cut, and ``recorded.cut`` says so."""
    info = recorded or Recorded(Path(path))
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with Path(path).open("rb") as fh:
        try:
            for record in StreamReader(fh, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message) and record.channel_id in channels:
                    channel = channels[record.channel_id]
                    info.messages += 1
                    yield schemas.get(channel.schema_id), channel, record
        except (EndOfFile, struct.error):  # a record cut short: the stream reader reads past the end
            info.cut = True  # the writer never finished: a crash, or a copy of a file still being written
