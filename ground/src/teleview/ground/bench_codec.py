"""``teleview bench codec``: what each video codec costs and keeps, on both simulated cameras, still and
during a pan.

The simulated PTZ (1920x1080, 30 fps) renders a 30 °/s gimbal pan, and the omni (3008x1504, 15 fps) a
30 °/s turn of the body (every pixel moves); each also holds still. Every codec setting then encodes the
same pictures with the camera's own coding settings (its preset, keyframe budget and refinement: a still
picture is coded until refined, then repeated, as the camera stream does) and the ground's decoder decodes
them, in one run: bytes per frame (keyframes apart), encode and decode ms per frame, PSNR and SSIM of the
picture the ground holds against the rendered one. JPEG at the cameras' default quality is the baseline
(a JPEG is its own keyframe).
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
from teleview.common.geometry import quat_from_euler, quat_to_matrix
from teleview.common.images import Image
from teleview.common.messages import FrameHeader
from teleview.common.rig import RigConfig
from teleview.common.video_encoder import Refinement, VideoEncoder
from teleview.ground.video_decoder import StreamDecoder
from teleview.sim.render import render_omni_fast, render_ptz
from teleview.sim.world import World, default_world

PAN_DEG_S = 30.0
FPS = {"ptz": 30.0, "omni": 15.0}
BITRATES_MBPS = (1.0, 2.0, 4.0)
CODECS: tuple[VideoCodec, ...] = ("h264", "hevc")
CAMERAS = ("ptz", "omni")
MOTIONS = ("pan", "still")
#: SSIM on every this many-th picture (it costs a quarter second a 1080p picture).
SSIM_EVERY = 6


@dataclass(frozen=True)
class CodecResult:
    camera: str
    motion: str
    codec: str
    bitrate_mbps: float | None
    bytes_per_frame: float  # the inter pictures (for JPEG: every picture)
    keyframe_bytes: float
    encode_ms: float
    decode_ms: float
    psnr_db: float
    ssim: float


def camera_pictures(
    camera: str, motion: str, frames: int, rig: RigConfig, world: World, *, progress: bool = True
) -> list[Image]:
    """``frames`` pictures of a camera at its rate: panning at 30 °/s (the PTZ on the gimbal, the omni
    with the body), or still (the same picture object, as the simulated camera hands it over)."""
    count = frames if motion == "pan" else 1
    pictures = []
    for i in tqdm(
        range(count), desc=f"bench codec: rendering the {camera}", disable=not progress, file=sys.stderr
    ):
        yaw = math.radians(PAN_DEG_S * i / FPS[camera])
        if camera == "ptz":
            pictures.append(render_ptz(world, rig.ptz.model(), quat_from_euler(yaw, math.radians(-5.0)), 5.0))
        else:
            r_wb = quat_to_matrix(quat_from_euler(yaw, 0.0))
            omni = rig.omni
            pictures.append(render_omni_fast(world, omni.camera(), r_wb @ omni.r_bo(), r_wb @ omni.t_bo()))
    return pictures if motion == "pan" else pictures * frames


def _scores(decoded: list[Image], truth: list[Image]) -> tuple[float, float]:
    psnr = float(np.mean([cv2.PSNR(d, t) for d, t in zip(decoded, truth, strict=True)]))
    grey = [
        (cv2.cvtColor(d, cv2.COLOR_BGR2GRAY), cv2.cvtColor(t, cv2.COLOR_BGR2GRAY))
        for d, t in zip(decoded, truth, strict=True)
    ]
    ssim = float(np.mean([structural_similarity(d, t, data_range=255) for d, t in grey[::SSIM_EVERY]]))
    return psnr, ssim


@dataclass(frozen=True)
class Job:
    """One camera, motion, codec and bitrate, coded with the camera's own settings."""

    camera: str
    motion: str
    codec: VideoCodec
    bitrate_mbps: float
    settings: CameraBase


def _encoder(job: Job, width: int, height: int) -> VideoEncoder:
    cfg = job.settings
    return VideoEncoder(
        job.codec,
        width,
        height,
        fps=FPS[job.camera],
        bitrate_bps=round(job.bitrate_mbps * 1e6),
        gop_s=cfg.gop_s,
        preset=cfg.preset,
        keyframe_bpp=cfg.keyframe_bpp,
    )


def bench_video(job: Job, pictures: list[Image]) -> CodecResult:
    height, width = pictures[0].shape[:2]
    fps, cfg = FPS[job.camera], job.settings
    encoder = _encoder(job, width, height)
    refine = Refinement(cfg.refine_db, round(cfg.gop_s * fps))
    decoder = StreamDecoder(job.camera, lambda _reason: None)
    sizes: list[tuple[int, bool]] = []
    encode_ms: list[float] = []
    decode_ms: list[float] = []
    decoded: list[Image] = []
    for i, picture in enumerate(pictures):
        new = i == 0 or picture is not pictures[i - 1]
        if not new and refine.done:  # a repeat, no bytes: the picture the ground holds stays
            decoded.append(decoded[-1])
            sizes.append((0, False))
            continue
        t0 = time.perf_counter()
        units = encoder.encode(picture, round(i * 1e9 / fps), refresh=new)
        encode_ms.append((time.perf_counter() - t0) * 1e3)
        data = b"".join(u.data for u in units)
        key = any(u.keyframe for u in units)
        sizes.append((len(data), key))
        refine.coded(new=new, keyframe=key, psnr_db=units[-1].psnr_db if units else None)
        header = FrameHeader(
            seq=i + 1,
            camera=job.camera,
            capture_ns=i,
            publish_ns=i,
            width=width,
            height=height,
            codec=job.codec,
            keyframe=key,
            crc32=zlib.crc32(data),
        )
        t0 = time.perf_counter()
        image = decoder.feed(header, data, size=(width, height))
        decode_ms.append((time.perf_counter() - t0) * 1e3)
        if image is None:
            raise RuntimeError(f"bench codec: {job.codec} picture {i + 1} did not decode: {decoder.stats()}")
        decoded.append(image)
    psnr, ssim = _scores(decoded, pictures)
    inter = [n for n, key in sizes if not key] or [n for n, _ in sizes]
    keys = [n for n, key in sizes if key]
    return CodecResult(
        job.camera,
        job.motion,
        job.codec,
        job.bitrate_mbps,
        float(np.mean(inter)),
        float(np.mean(keys)) if keys else 0.0,
        float(np.median(encode_ms)),
        float(np.median(decode_ms)),
        psnr,
        ssim,
    )


def bench_jpeg(camera: str, motion: str, pictures: list[Image], quality: int) -> CodecResult:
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
        camera,
        motion,
        "jpeg",
        None,
        mean,
        mean,
        float(np.median(encode_ms)),
        float(np.median(decode_ms)),
        psnr,
        ssim,
    )


def run_bench(
    *,
    seconds: float = 4.0,
    bitrates: Sequence[float] = BITRATES_MBPS,
    codecs: Sequence[VideoCodec] = CODECS,
    cameras: Sequence[str] = CAMERAS,
    motions: Sequence[str] = MOTIONS,
    rig: RigConfig | None = None,
    progress: bool = True,
) -> list[CodecResult]:
    """Every camera and motion, every codec at every bitrate, and JPEG, on the same pictures, with each
    camera's coding settings from ``rig`` (default: the built-in rig's)."""
    rig, world = rig or RigConfig(), default_world()
    onboard = rig.onboard
    results = []
    for camera in cameras:
        cfg = getattr(onboard, camera)
        for motion in motions:
            pictures = camera_pictures(
                camera, motion, max(2, round(seconds * FPS[camera])), rig, world, progress=progress
            )
            jobs = [Job(camera, motion, codec, rate, cfg) for codec in codecs for rate in bitrates]
            for job in tqdm(
                jobs,
                desc=f"bench codec: coding the {camera} ({motion})",
                disable=not progress,
                file=sys.stderr,
            ):
                results.append(bench_video(job, pictures))
            results.append(bench_jpeg(camera, motion, pictures, cfg.jpeg_quality))
    return results


def format_results(results: Sequence[CodecResult]) -> str:
    head = (
        "camera",
        "motion",
        "codec",
        "Mbit/s",
        "KB/frame",
        "KB/key",
        "enc ms",
        "dec ms",
        "PSNR dB",
        "SSIM",
    )
    lines = ["{:<6} {:<6} {:<6} {:>6} {:>9} {:>8} {:>7} {:>7} {:>8} {:>6}".format(*head)]
    for r in results:
        rate = "-" if r.bitrate_mbps is None else f"{r.bitrate_mbps:g}"
        lines.append(
            f"{r.camera:<6} {r.motion:<6} {r.codec:<6} {rate:>6} "
            f"{r.bytes_per_frame / 1000:9.1f} {r.keyframe_bytes / 1000:8.1f} "
            f"{r.encode_ms:7.2f} {r.decode_ms:7.2f} {r.psnr_db:8.2f} {r.ssim:6.3f}"
        )
    return "\n".join(lines)


def as_json(results: Sequence[CodecResult]) -> dict[str, object]:
    return {"results": [asdict(r) for r in results]}
