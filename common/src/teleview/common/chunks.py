"""Frames in pieces, so a slow link is never backlogged by a whole frame.

On a constrained link the onboard service sends each JPEG as pieces of :data:`CHUNK_BYTES`, spread over
part of the frame interval (:mod:`teleview.onboard.pacer`): Zenoh would otherwise hand a 60 KB frame to
the socket at once, and every attitude sample behind it on the radio waits for all of it (60 ms at 1 MB/s).
Pieces let the attitude through between them. Each piece carries the frame's header with its index; the
ground and the recorder put the frame back together.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec

from teleview.common.messages import FrameHeader

CHUNK_BYTES = 8 * 1024
MAX_CHUNKS = 2048  # 16 MB: above any frame the ground accepts
IN_PROGRESS = 3  # frames of one camera being put together at once


def split(
    header: FrameHeader, jpeg: bytes, chunk_bytes: int = CHUNK_BYTES
) -> list[tuple[FrameHeader, bytes]]:
    """(header, piece) for each piece of ``jpeg``; one whole frame when it fits in one piece."""
    n = max(1, -(-len(jpeg) // chunk_bytes))
    if n == 1:
        return [(header, jpeg)]
    return [
        (
            msgspec.structs.replace(header, chunk=i, chunks=n, size=len(jpeg)),
            jpeg[i * chunk_bytes : (i + 1) * chunk_bytes],
        )
        for i in range(n)
    ]


class ChunkError(ValueError):
    """A piece that cannot belong to a frame; ``reason`` names why, for counters."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass
class _Partial:
    header: FrameHeader
    pieces: dict[int, bytes] = field(default_factory=dict)


class Assembler:
    """Puts pieces back into frames, per camera. Not thread-safe: one subscriber callback feeds it."""

    def __init__(self) -> None:
        self._partial: dict[tuple[str, int], _Partial] = {}
        self.incomplete = 0  # frames given up when newer ones completed

    def add(self, header: FrameHeader, piece: bytes) -> tuple[FrameHeader, bytes] | None:
        """The whole frame once its last piece is in, else None; :class:`ChunkError` for a bad piece."""
        if header.chunks == 1:
            return header, piece
        if not (1 < header.chunks <= MAX_CHUNKS and 0 <= header.chunk < header.chunks):
            raise ChunkError("bad_chunk", f"piece {header.chunk} of {header.chunks}")
        if not 0 < header.size <= header.chunks * CHUNK_BYTES * 4:
            raise ChunkError("bad_chunk", f"frame of {header.size} bytes in {header.chunks} pieces")
        key = (header.camera, header.seq)
        partial = self._partial.get(key)
        if partial is None:
            partial = self._partial[key] = _Partial(header)
        elif (partial.header.chunks, partial.header.size) != (header.chunks, header.size):
            raise ChunkError("bad_chunk", f"{header.camera} frame {header.seq}: pieces disagree on its size")
        partial.pieces[header.chunk] = piece
        if len(partial.pieces) < header.chunks:
            self._forget_oldest(header.camera)
            return None
        del self._partial[key]
        jpeg = b"".join(partial.pieces[i] for i in range(header.chunks))
        # Older frames of this camera still missing pieces will not be shown: give them up.
        for old in [k for k in self._partial if k[0] == header.camera and k[1] < header.seq]:
            del self._partial[old]
            self.incomplete += 1
        if len(jpeg) != header.size:
            raise ChunkError(
                "bad_chunk", f"{header.camera} frame {header.seq}: {len(jpeg)} of {header.size} bytes"
            )
        return msgspec.structs.replace(partial.header, chunk=0, chunks=1, size=0), jpeg

    def _forget_oldest(self, camera: str) -> None:
        mine = sorted(k for k in self._partial if k[0] == camera)
        stale = mine[:-IN_PROGRESS]
        if len(self._partial) - len(stale) > 4 * IN_PROGRESS:  # many cameras at once: a flood, not video
            stale += [k for k in self._partial if k not in stale][: len(self._partial) - 4 * IN_PROGRESS]
        for old in stale:
            del self._partial[old]
            self.incomplete += 1
