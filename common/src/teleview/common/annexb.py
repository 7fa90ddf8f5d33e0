"""H.264/H.265 access units in Annex B form: their NAL units, and whether one starts a decodable picture.

An access unit is one or more NAL units, each after a start code (``00 00 01`` or ``00 00 00 01``). The
ground checks what the header claims against what the bytes say: a keyframe must carry the parameter
sets (H.264: SPS + PPS; H.265: VPS + SPS + PPS) and an IDR/IRAP picture, so a decoder that starts there
needs nothing from before it.
"""

from __future__ import annotations

import re
from typing import Literal

VideoCodec = Literal["h264", "hevc"]

_START = re.compile(b"\x00\x00\x01")

# H.264 (ITU-T H.264 Table 7-1): coded slice of an IDR picture, SPS, PPS.
H264_IDR, H264_SPS, H264_PPS = 5, 7, 8
# H.265 (ITU-T H.265 Table 7-1): IRAP pictures are types 16-21 (BLA, IDR, CRA); VPS, SPS, PPS.
HEVC_IRAP = range(16, 22)
HEVC_VPS, HEVC_SPS, HEVC_PPS = 32, 33, 34


def starts_with_start_code(data: bytes) -> bool:
    return data.startswith((b"\x00\x00\x01", b"\x00\x00\x00\x01"))


def nal_types(data: bytes, codec: VideoCodec) -> list[int]:
    """The NAL unit types in ``data``, in order (empty if it has no start code)."""
    types = []
    for m in _START.finditer(data):
        at = m.end()
        if at >= len(data):
            break
        header = data[at]
        types.append(header & 0x1F if codec == "h264" else (header >> 1) & 0x3F)
    return types


def is_keyframe(data: bytes, codec: VideoCodec) -> bool:
    """Whether ``data`` can be decoded with nothing before it: parameter sets and an IDR/IRAP picture."""
    types = set(nal_types(data, codec))
    if codec == "h264":
        return {H264_SPS, H264_PPS, H264_IDR} <= types
    return {HEVC_VPS, HEVC_SPS, HEVC_PPS} <= types and any(t in HEVC_IRAP for t in types)
