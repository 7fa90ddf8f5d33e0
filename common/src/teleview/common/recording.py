"""How teleview stores frames in MCAP: ``foxglove.CompressedImage`` messages in JSON, so Foxglove opens them.

The JSON encoding of Foxglove's schemas carries bytes as base64. The teleview frame header rides along
in ``teleview_header`` (extra fields are ignored by Foxglove).
"""

from __future__ import annotations

import base64
import json
from typing import Any

COMPRESSED_IMAGE = "foxglove.CompressedImage"
COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    "title": COMPRESSED_IMAGE,
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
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
