"""Inter-coded streams end to end in one process: the onboard encoder's access units through the ground's
decoder — in order, a gap or a damaged unit never shown, a keyframe asked for and taken."""

from __future__ import annotations

import zlib

import cv2
import numpy as np
import pytest

from teleview.common import annexb
from teleview.common.messages import FrameHeader
from teleview.common.video_encoder import EncoderError, VideoEncoder
from teleview.ground.video_decoder import StreamDecoder

W, H = 320, 192


def pictures(n: int, seed: int = 0, blur: float = 2.0) -> list[np.ndarray]:
    """A textured scene panning right a few pixels a picture, as a gimbal pan looks."""
    rng = np.random.default_rng(seed)
    wide = cv2.GaussianBlur(rng.integers(0, 255, (H, W + 4 * n, 3), np.uint8), (7, 7), blur)
    return [np.ascontiguousarray(wide[:, 4 * i : 4 * i + W]) for i in range(n)]


def unit_header(seq: int, codec: str, data: bytes, keyframe: bool) -> FrameHeader:
    """The header the onboard service sends with access unit ``seq``."""
    return FrameHeader(
        seq=seq,
        camera="ptz",
        capture_ns=seq - 1,
        publish_ns=seq - 1,
        width=W,
        height=H,
        codec=codec,  # type: ignore[arg-type]
        keyframe=keyframe,
        crc32=zlib.crc32(data),
    )


def stream(codec: str, n: int, *, keyframes: tuple[int, ...] = ()) -> list[tuple[FrameHeader, bytes]]:
    enc = VideoEncoder(codec, W, H, fps=30.0, bitrate_bps=1_000_000, gop_s=10.0)  # type: ignore[arg-type]
    out = []
    for i, img in enumerate(pictures(n)):
        units = enc.encode(img, 1_000_000_000 + i * 33_333_333, keyframe=i in keyframes)
        data = b"".join(u.data for u in units)
        out.append((unit_header(i + 1, codec, data, any(u.keyframe for u in units)), data))
    return out


@pytest.mark.parametrize("codec", ["h264", "hevc"])
def test_every_picture_decodes_in_order_and_matches_what_was_encoded(codec: str) -> None:
    units = stream(codec, 30)
    assert units[0][0].keyframe and annexb.is_keyframe(units[0][1], codec)  # type: ignore[arg-type]
    assert not any(h.keyframe for h, _ in units[1:])  # no B-frames, no extra keyframes
    requests: list[str] = []
    dec = StreamDecoder("ptz", requests.append)
    truth = pictures(30)
    for (header, data), img in zip(units, truth, strict=True):
        out = dec.feed(header, data, size=(W, H))
        assert out is not None and out.shape == (H, W, 3)
        assert cv2.PSNR(out, img) > 30, header.seq  # the picture of this very unit: no frame of delay
    assert dec.state == "decoding" and dec.counts["decoded"] == 30 and not requests


def test_joined_mid_gop_it_shows_nothing_until_a_keyframe_and_asks_for_one() -> None:
    units = stream("h264", 20, keyframes=(12,))
    requests: list[str] = []
    dec = StreamDecoder("ptz", requests.append)
    shown = [dec.feed(h, d, size=(W, H)) for h, d in units[5:]]
    assert all(s is None for s in shown[:7])  # units 6-12: inter pictures without their references
    assert all(s is not None for s in shown[7:])  # from the keyframe (unit 13) on
    assert dec.counts["skipped_waiting"] == 7 and dec.counts["keyframes_taken"] == 1
    assert requests  # it asked (once: requests are rate-limited)
    assert len(requests) == dec.counts["keyframe_requests"] == 1


def test_a_gap_stops_the_pictures_until_the_next_keyframe() -> None:
    units = stream("h264", 24, keyframes=(15,))
    requests: list[str] = []
    dec = StreamDecoder("ptz", requests.append)
    shown = []
    for header, data in units:
        if header.seq == 8:
            continue  # lost on the way
        shown.append((header.seq, dec.feed(header, data, size=(W, H)) is not None))
    # FFmpeg would conceal the lost reference and go on; the frame numbers stop it.
    assert [seq for seq, ok in shown if not ok] == list(range(9, 16))
    assert dec.counts["gaps"] == 1 and requests and requests[0] == "gap"


def test_a_picture_fed_without_a_size_is_made_later_and_only_the_newest() -> None:
    """While nothing needs the pictures the ground decodes, converting none; the newest is made on demand."""
    units, truth = stream("h264", 10), pictures(10)
    dec = StreamDecoder("ptz", lambda _reason: None)
    for header, data in units:
        assert dec.feed(header, data) is None
    assert dec.picture(9, (W, H)) is None  # not the newest
    newest = dec.picture(10, (W, H))
    assert newest is not None and cv2.PSNR(newest, truth[-1]) > 30
    assert dec.picture(10, (W // 2, H // 2)).shape == (H // 2, W // 2, 3)  # type: ignore[union-attr]
    dec.feed(*units[3])  # a gap: waiting for a keyframe, so nothing to make
    assert dec.picture(10, (W, H)) is None and dec.picture(4, (W, H)) is None


def test_damaged_truncated_or_garbage_units_are_counted_and_never_shown() -> None:
    units = stream("h264", 6)
    dec = StreamDecoder("ptz", lambda _reason: None)
    assert dec.feed(*units[0], size=(W, H)) is not None
    header, data = units[1]
    assert dec.feed(header, data[: len(data) // 2], size=(W, H)) is None  # truncated: its CRC says so
    assert dec.counts["damaged"] == 1 and dec.state == "waiting-keyframe"
    # Garbage behind a valid header, CRC and all: the decoder's own error, or a keyframe that is not one.
    garbage = b"\x00\x00\x00\x01\x65" + bytes(np.random.default_rng(1).integers(0, 255, 300, np.uint8))
    fake = FrameHeader(
        seq=3,
        camera="ptz",
        capture_ns=3,
        publish_ns=3,
        width=W,
        height=H,
        codec="h264",
        keyframe=True,
        crc32=zlib.crc32(garbage),
    )
    assert dec.feed(fake, garbage, size=(W, H)) is None
    assert dec.state == "waiting-keyframe" and dec.counts["skipped_waiting"] >= 1


def test_the_encoder_refuses_an_odd_size_and_a_picture_of_another_size() -> None:
    with pytest.raises(EncoderError, match="even"):
        VideoEncoder("h264", 321, 192, fps=30.0, bitrate_bps=500_000)
    enc = VideoEncoder("h264", W, H, fps=30.0, bitrate_bps=500_000, name="ptz")
    with pytest.raises(EncoderError, match="ptz: picture 160x96"):
        enc.encode(np.zeros((96, 160, 3), np.uint8), 0)


def test_a_new_bitrate_takes_effect_while_the_stream_runs() -> None:
    enc = VideoEncoder("h264", W, H, fps=30.0, bitrate_bps=2_000_000, gop_s=60.0)
    imgs = pictures(120, seed=3, blur=0.6)  # fine detail: more than either target would carry
    sizes = []
    for i, img in enumerate(imgs):
        if i == 60:
            enc.set_bitrate(200_000)
        sizes.append(sum(len(u.data) for u in enc.encode(img, i * 33_333_333)))
    high, low = np.mean(sizes[30:60]), np.mean(sizes[90:])
    assert low < high / 3, (high, low)


def test_intra_refresh_spreads_the_keyframe_over_the_gop() -> None:
    """With ``intra_refresh`` no picture after the first is a keyframe-sized spike, and a decoder that
    starts at the first still decodes every picture."""
    # One thread each: the same bytes every run (the sliced threads' rate control varies a little).
    gop = VideoEncoder("h264", W, H, fps=30.0, bitrate_bps=1_000_000, gop_s=0.5, threads=1)
    refresh = VideoEncoder(
        "h264", W, H, fps=30.0, bitrate_bps=1_000_000, gop_s=0.5, intra_refresh=True, threads=1
    )
    sizes: dict[str, list[int]] = {"gop": [], "refresh": []}
    dec = StreamDecoder("ptz", lambda _reason: None)
    for i, img in enumerate(pictures(60, seed=5)):
        for name, enc in (("gop", gop), ("refresh", refresh)):
            units = enc.encode(img, i * 33_333_333)
            data = b"".join(u.data for u in units)
            sizes[name].append(len(data))
            if name == "refresh":
                header = unit_header(i + 1, "h264", data, any(u.keyframe for u in units))
                assert dec.feed(header, data, size=(W, H)) is not None
    median = {name: float(np.median(s[1:])) for name, s in sizes.items()}
    assert max(sizes["gop"][1:]) > 3 * median["gop"]  # the keyframes every 0.5 s stand out
    assert max(sizes["refresh"][1:]) < 2.5 * median["refresh"]  # refreshed a column at a time
