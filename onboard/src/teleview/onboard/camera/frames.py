"""What a camera stream's encoder thread makes of a capture and hands to publishing."""

from __future__ import annotations

from dataclasses import dataclass

from teleview.common.devices import Codec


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
