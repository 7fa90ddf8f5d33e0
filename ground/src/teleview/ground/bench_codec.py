"""``teleview bench codec``: what each video codec costs and keeps, on the simulated rig during a pan.

The simulated PTZ (1920x1080) renders a 30 °/s pan once; every codec setting then encodes the same
pictures and the ground's decoder decodes them, in one run: bytes per frame (keyframes apart), encode and
decode ms per frame, PSNR and SSIM of the decoded picture against the rendered one. JPEG at the cameras'
default quality is the baseline (a JPEG is its own keyframe).
"""

from __future__ import annotations

import math
import sys
import time
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from skimage.metrics import structural_similarity
from tqdm import tqdm

from teleview.common.annexb import VideoCodec
from teleview.common.devices import CameraBase
from teleview.common.geometry import quat_from_euler
from teleview.common.images import Image
from teleview.common.messages import FrameHeader
from teleview.common.rig import RigConfig
from teleview.common.video_encoder import VideoEncoder
from teleview.ground.video_decoder import StreamDecoder
from teleview.sim.render import render_ptz
from teleview.sim.world import default_world

PAN_DEG_S = 30.0
FPS = 30.0
BITRATES_MBPS = (1.0, 2.0, 4.0)
CODECS: tuple[VideoCodec, ...] = ("h264", "hevc")
#: SSIM on every this many-th picture (it costs a quarter second a 1080p picture).
SSIM_EVERY = 6


@dataclass(frozen=True)
class CodecResult:
    codec: str
    bitrate_mbps: float | None
    bytes_per_frame: float  # the inter pictures (for JPEG: every picture)
    keyframe_bytes: float
    encode_ms: float
    decode_ms: float
    psnr_db: float
    ssim: float


def pan_pictures(frames: int, *, progress: bool = True) -> list[Image]:
    """The simulated PTZ during a 30 °/s pan, at 30 fps."""
    rig, world = RigConfig(), default_world()
    model = rig.ptz.model()
    return [
        render_ptz(
            world, model, quat_from_euler(math.radians(PAN_DEG_S * i / FPS), math.radians(-5.0), 0.0), 5.0
        )
        for i in tqdm(
            range(frames), desc="bench codec: rendering the pan", disable=not progress, file=sys.stderr
        )
    ]


def _scores(decoded: list[Image], truth: list[Image]) -> tuple[float, float]:
    psnr = float(np.mean([cv2.PSNR(d, t) for d, t in zip(decoded, truth, strict=True)]))
    grey = [
        (cv2.cvtColor(d, cv2.COLOR_BGR2GRAY), cv2.cvtColor(t, cv2.COLOR_BGR2GRAY))
        for d, t in zip(decoded, truth, strict=True)
    ]
    ssim = float(np.mean([structural_similarity(d, t, data_range=255) for d, t in grey[::SSIM_EVERY]]))
    return psnr, ssim


def bench_video(codec: VideoCodec, bitrate_mbps: float, pictures: list[Image], gop_s: float) -> CodecResult:
    height, width = pictures[0].shape[:2]
    encoder = VideoEncoder(codec, width, height, fps=FPS, bitrate_bps=round(bitrate_mbps * 1e6), gop_s=gop_s)
    decoder = StreamDecoder("ptz", lambda _reason: None)
    sizes: list[tuple[int, bool]] = []
    encode_ms, decode_ms, decoded = [], [], []
    for i, picture in enumerate(pictures):
        t0 = time.perf_counter()
        units = encoder.encode(picture, round(i * 1e9 / FPS))
        encode_ms.append((time.perf_counter() - t0) * 1e3)
        data = b"".join(u.data for u in units)
        key = any(u.keyframe for u in units)
        sizes.append((len(data), key))
        header = FrameHeader(
            seq=i + 1,
            camera="ptz",
            capture_ns=i,
            publish_ns=i,
            width=width,
            height=height,
            codec=codec,
            keyframe=key,
            crc32=zlib.crc32(data),
        )
        t0 = time.perf_counter()
        image = decoder.feed(header, data, size=(width, height))
        decode_ms.append((time.perf_counter() - t0) * 1e3)
        if image is None:
            raise RuntimeError(f"bench codec: {codec} picture {i + 1} did not decode: {decoder.stats()}")
        decoded.append(image)
    psnr, ssim = _scores(decoded, pictures)
    inter = [n for n, key in sizes if not key] or [n for n, _ in sizes]
    keys = [n for n, key in sizes if key]
    return CodecResult(
        codec,
        bitrate_mbps,
        float(np.mean(inter)),
        float(np.mean(keys)) if keys else 0.0,
        float(np.median(encode_ms)),
        float(np.median(decode_ms)),
        psnr,
        ssim,
    )


def bench_jpeg(pictures: list[Image], quality: int) -> CodecResult:
    sizes, encode_ms, decode_ms, decoded = [], [], [], []
    for picture in pictures:
        t0 = time.perf_counter()
        ok, buf = cv2.imencode(".jpg", picture, [cv2.IMWRITE_JPEG_QUALITY, quality])
        encode_ms.append((time.perf_counter() - t0) * 1e3)
        assert ok
        t0 = time.perf_counter()
        decoded.append(np.asarray(cv2.imdecode(buf, cv2.IMREAD_COLOR), np.uint8))
        decode_ms.append((time.perf_counter() - t0) * 1e3)
        sizes.append(len(buf))
    psnr, ssim = _scores(decoded, pictures)
    mean = float(np.mean(sizes))
    return CodecResult(
        "jpeg", None, mean, mean, float(np.median(encode_ms)), float(np.median(decode_ms)), psnr, ssim
    )


def run_bench(
    *,
    seconds: float = 4.0,
    bitrates: Sequence[float] = BITRATES_MBPS,
    codecs: Sequence[VideoCodec] = CODECS,
    progress: bool = True,
) -> list[CodecResult]:
    """Every codec at every bitrate, and JPEG, on the same pictures (a keyframe every 2 s)."""
    pictures = pan_pictures(max(2, round(seconds * FPS)), progress=progress)
    jobs = [(codec, rate) for codec in codecs for rate in bitrates]
    results = []
    for codec, rate in tqdm(jobs, desc="bench codec: coding", disable=not progress, file=sys.stderr):
        results.append(bench_video(codec, rate, pictures, gop_s=CameraBase().gop_s))
    results.append(bench_jpeg(pictures, CameraBase().jpeg_quality))
    return results


def format_results(results: Sequence[CodecResult]) -> str:
    head = ("codec", "Mbit/s", "KB/frame", "KB/key", "enc ms", "dec ms", "PSNR dB", "SSIM")
    lines = ["{:<6} {:>6} {:>9} {:>8} {:>7} {:>7} {:>8} {:>6}".format(*head)]
    for r in results:
        rate = "-" if r.bitrate_mbps is None else f"{r.bitrate_mbps:g}"
        lines.append(
            f"{r.codec:<6} {rate:>6} {r.bytes_per_frame / 1000:9.1f} {r.keyframe_bytes / 1000:8.1f} "
            f"{r.encode_ms:7.2f} {r.decode_ms:7.2f} {r.psnr_db:8.2f} {r.ssim:6.3f}"
        )
    return "\n".join(lines)


def as_json(results: Sequence[CodecResult]) -> dict[str, object]:
    return {"results": [asdict(r) for r in results]}
