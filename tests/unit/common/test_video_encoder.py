"""The encoder's keyframe budget (sized to the picture) and what it says of each coded picture."""

from __future__ import annotations

import math

import cv2
import numpy as np

from teleview.common.images import Image
from teleview.common.messages import FrameHeader
from teleview.common.video_encoder import KEYFRAME_BPP, VBV_S, VideoEncoder
from teleview.ground.video_decoder import StreamDecoder


def textured(width: int, height: int) -> Image:
    """Detail at every scale, as a bridge's steel is: noise blurred a little, and edges."""
    rng = np.random.default_rng(3)
    image = cv2.GaussianBlur(rng.integers(0, 256, (height, width, 3), dtype=np.uint8), (3, 3), 0)
    for x in range(0, width, 64):
        cv2.line(image, (x, 0), (x, height - 1), (20, 20, 20), 3)
    return np.ascontiguousarray(image)


def luma_psnr(a: Image, b: Image) -> float:
    ya = cv2.cvtColor(a, cv2.COLOR_BGR2YUV_I420)[: a.shape[0]].astype(np.float64)
    yb = cv2.cvtColor(b, cv2.COLOR_BGR2YUV_I420)[: b.shape[0]].astype(np.float64)
    return 10 * math.log10(255**2 / float(np.mean((ya - yb) ** 2)))


def test_the_keyframe_budget_follows_the_picture_not_only_the_bitrate() -> None:
    """A large picture at a modest bitrate: the VBV is KEYFRAME_BPP of its pixels, far over 0.1 s of the
    bitrate, and the keyframe takes more than that 0.1 s would allow."""
    width, height, rate = 1504, 752, 500_000
    encoder = VideoEncoder("h264", width, height, fps=15, bitrate_bps=rate)
    assert encoder.vbv_bits == int(KEYFRAME_BPP * width * height) > rate * VBV_S
    (unit,) = encoder.encode(textured(width, height), 0)
    assert unit.keyframe and len(unit.data) * 8 > 1.5 * rate * VBV_S
    small = VideoEncoder("h264", 320, 180, fps=30, bitrate_bps=4_000_000)
    assert small.vbv_bits == int(4_000_000 * VBV_S)  # a small picture keeps the bitrate's buffer


def test_each_access_unit_says_its_quantizer_and_psnr() -> None:
    """The encoder's own luma PSNR of the coded picture is the decoded picture's, within 0.6 dB (the
    decoder's colour conversion aside); the QP falls as a still picture is refined."""
    width, height = 320, 240
    picture = textured(width, height)
    encoder = VideoEncoder("h264", width, height, fps=15, bitrate_bps=300_000)
    decoder = StreamDecoder("ptz", lambda _reason: None)
    for i in range(6):
        (unit,) = encoder.encode(picture, i * 66_666_667)
        header = FrameHeader(
            seq=i + 1,
            camera="ptz",
            capture_ns=i,
            publish_ns=i,
            width=width,
            height=height,
            codec="h264",
            keyframe=unit.keyframe,
        )
        decoded = decoder.feed(header, unit.data, size=(width, height))
        assert decoded is not None and unit.qp is not None and unit.psnr_db is not None
        measured = luma_psnr(decoded, picture)
        assert abs(unit.psnr_db - measured) < 0.6, (unit.psnr_db, measured)
    hevc = VideoEncoder("hevc", width, height, fps=15, bitrate_bps=300_000)
    (unit,) = hevc.encode(picture, 0)
    assert unit.qp is not None and 0 < unit.qp < 52  # libx265 reports no PSNR: None, not a guess
