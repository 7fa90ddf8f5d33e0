"""A live calibration capture of the servo cell's stereo pair: the side-by-side JPEG pairs the stereo
source publishes (``teleview/{c}/stereo/jpeg``), the board found in both halves, a pair saved when it is
steady and adds a part of the left image or a board pose not yet seen, as ``left_NNN``/``right_NNN``
beside a ``capture.json`` rewritten after each save (what ``teleview calibrate stereo`` reads)."""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import zenoh

from teleview.calibrate.coverage import Coverage
from teleview.calibrate.recorder import CaptureError, Found, steady
from teleview.calibrate.views_io import CAPTURE_FILE
from teleview.cell.optics import FOCAL_PX
from teleview.common import keys
from teleview.common.board import Board
from teleview.common.service import ServiceBase
from teleview.common.session import FRAMES, publisher

#: The width ``FOCAL_PX`` is the focal length at: the pose of the board is judged with it, scaled.
FOCAL_WIDTH = 1280
#: Corners both halves must show for a pair to count.
MIN_COMMON = 6


class LiveStereo(ServiceBase):
    """The newest stereo pair of ``cell``, as JPEG bytes with its capture time, and the coverage out."""

    def __init__(self, cell: str, *, connect: Sequence[str], listen: Sequence[str] = (),
                 zenoh_config: str | None = None) -> None:  # fmt: skip
        super().__init__("calibrate", cell, connect=connect, listen=listen, zenoh_config=zenoh_config)
        self._lock = threading.Lock()
        self._pair: tuple[bytes, int] | None = None
        self._count = 0
        self._pub: zenoh.Publisher | None = None

    def start(self) -> None:
        session = self.open()
        self._pub = publisher(session, keys.calibration(self.entity), FRAMES)
        self.declare(session.declare_subscriber(keys.stereo(self.entity), self._on_pair))
        self.announce_up("capturing the stereo pair")

    def _on_pair(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._count += 1
            self._pair = (sample.payload.to_bytes(), self._count)

    def newest(self) -> tuple[np.ndarray, int] | None:
        """The newest pair, decoded (grey, side by side), and its arrival number; None before the first."""
        with self._lock:
            pair = self._pair
        if pair is None:
            return None
        image = cv2.imdecode(np.frombuffer(pair[0], np.uint8), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise CaptureError("a stereo pair does not decode as JPEG")
        return np.asarray(image), pair[1]

    def publish_coverage(self, state: bytes) -> None:
        if self._pub is not None:
            self._pub.put(state)

    def close(self) -> None:
        self.request_stop()
        self.close_base()


@dataclass
class StereoRecorder:
    """``wanted`` pairs of ``board`` into ``out``; tilts past ``tilt_deg`` count as tilted."""

    out: Path
    board: Board
    wanted: int
    tilt_deg: float = 20.0
    coverage: Coverage | None = None
    entries: list[dict[str, str]] = field(default_factory=list)
    last: Found | None = None
    note: str = "waiting for the stereo pairs"

    def offer(self, pair: np.ndarray) -> str | None:
        """Consider a side-by-side pair (grey); what was saved, or None (``note`` then says why)."""
        if pair.shape[1] % 2:
            raise CaptureError(f"a side-by-side pair needs an even width, got {pair.shape[1]}")
        half = pair.shape[1] // 2
        left, right = np.ascontiguousarray(pair[:, :half]), np.ascontiguousarray(pair[:, half:])
        size = (left.shape[1], left.shape[0])
        if self.coverage is None:
            self.coverage = Coverage(size, self.wanted, self.tilt_deg)
        elif size != self.coverage.size:
            raise CaptureError(f"the pairs changed size: {size[0]}x{size[1]}, before {self.coverage.size}")
        found, other = (self._find(half) for half in (left, right))
        if found is None or other is None or len(np.intersect1d(found.ids, other.ids)) < MIN_COMMON:
            self.note = "the board is not in both cameras' views"
            return None
        before, self.last = self.last, found
        if not steady(before, found):
            self.note = "hold the board still"
            return None
        focal = FOCAL_PX * size[0] / FOCAL_WIDTH
        centre = np.array([(size[0] - 1) / 2, (size[1] - 1) / 2])
        pose = self.coverage.pose(self.board.points()[found.ids], (found.pixels - centre) / focal)
        why = self.coverage.worth(found.pixels, pose)
        if why is None:
            self.note = "move the board to what is missing"
            return None
        n = len(self.entries)
        entry = {"left": f"left_{n:03d}.png", "right": f"right_{n:03d}.png"}
        for image, name in ((left, entry["left"]), (right, entry["right"])):
            if not cv2.imwrite(str(self.out / name), image):
                raise CaptureError(f"cannot write {self.out / name}")
        self.coverage.add(found.pixels, pose)
        self.entries.append(entry)
        meta = {
            "board": self.board.text,
            "camera": "stereo",
            "size": list(size),
            "live": True,
            "views": self.entries,
        }
        tmp = self.out / f".{CAPTURE_FILE}.tmp"
        tmp.write_text(json.dumps(meta, indent=2))
        os.replace(tmp, self.out / CAPTURE_FILE)
        self.note = ""
        return f"saved {entry['left']}, {entry['right']}: {why}"

    def _find(self, grey: np.ndarray) -> Found | None:
        detected = self.board.detect(grey)
        return None if detected is None else Found(detected[0], detected[1])

    @property
    def complete(self) -> bool:
        return self.coverage is not None and self.coverage.complete

    def lines(self) -> list[str]:
        if self.coverage is None:
            return ["stereo: no pair yet"]
        c = self.coverage
        lacking = "" if c.complete else "; missing: " + (", ".join(c.missing()) or "more views")
        return [f"stereo: {len(c.saved)}/{c.wanted} pairs{lacking}", *(f"  {row}" for row in c.grid_text())]

    def message(self) -> dict[str, object]:
        state = self.coverage.message() if self.coverage is not None else {"saved": 0, "wanted": self.wanted}
        return {
            "camera": "stereo",
            "step": "pair",
            "steps": 1,
            "note": self.note,
            "done": self.complete,
            **state,
        }
