"""Frames in pieces: split and put back together, in any order, with bad pieces refused by reason."""

from __future__ import annotations

import os
import random

import msgspec
import pytest

from teleview.common import chunks
from teleview.common.messages import FrameHeader


def frame(seq: int, size: int) -> tuple[FrameHeader, bytes]:
    return FrameHeader(seq=seq, camera="ptz", capture_ns=seq, publish_ns=0, width=64, height=48), os.urandom(
        size
    )


def test_a_frame_comes_back_whole_from_pieces_in_any_order() -> None:
    header, jpeg = frame(1, 50_000)
    pieces = chunks.split(header, jpeg)
    assert len(pieces) == 7 and all(len(p) <= chunks.CHUNK_BYTES for _, p in pieces)
    random.Random(1).shuffle(pieces)
    assembler = chunks.Assembler()
    results = [assembler.add(h, p) for h, p in pieces]
    assert results[:-1] == [None] * 6
    whole = results[-1]
    assert whole is not None and whole[1] == jpeg
    assert (whole[0].chunk, whole[0].chunks, whole[0].size) == (0, 1, 0) and whole[0].seq == 1
    small_header, small = frame(2, 100)
    assert chunks.split(small_header, small) == [(small_header, small)]  # one piece: sent whole


def test_a_frame_missing_pieces_is_given_up_when_a_newer_one_completes() -> None:
    assembler = chunks.Assembler()
    old = chunks.split(*frame(1, 20_000))
    new = chunks.split(*frame(2, 20_000))
    assert assembler.add(*old[0]) is None  # the rest of frame 1 was lost
    assert [assembler.add(h, p) for h, p in new][-1] is not None
    assert assembler.incomplete == 1


def test_bad_pieces_are_refused_by_reason() -> None:
    header, jpeg = frame(1, 20_000)
    good = chunks.split(header, jpeg)
    assembler = chunks.Assembler()
    for bad in (
        msgspec.structs.replace(good[0][0], chunk=5),  # beyond its count
        msgspec.structs.replace(good[0][0], chunks=chunks.MAX_CHUNKS + 1),
        msgspec.structs.replace(good[0][0], size=0),
    ):
        with pytest.raises(chunks.ChunkError) as info:
            assembler.add(bad, b"x")
        assert info.value.reason == "bad_chunk"
    assembler.add(*good[0])
    with pytest.raises(chunks.ChunkError, match="disagree"):
        assembler.add(msgspec.structs.replace(good[1][0], size=19_000), good[1][1])


def test_a_flood_of_partial_frames_stays_bounded() -> None:
    assembler = chunks.Assembler()
    for seq in range(1, 200):
        header, jpeg = frame(seq, 20_000)
        assembler.add(*chunks.split(header, jpeg)[0])
        assembler.add(
            msgspec.structs.replace(chunks.split(header, jpeg)[0][0], camera=f"cam{seq}"), b"x" * 10
        )
    assert len(assembler._partial) <= 4 * chunks.IN_PROGRESS + 1  # the bound under test
