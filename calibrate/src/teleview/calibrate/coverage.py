"""What a live calibration capture still lacks: the parts of the image no saved view's corners reached,
and the board poses (frontal, tilted each way) not yet seen; which new view is worth saving; and the
state as text for the terminal and as a message for the operator page."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from teleview.common.cameras import F64, Mask

#: The image's grid of cells, across and down.
GRID = (6, 4)
#: A cell counts as reached when this many corners of saved views fell in it.
CORNERS_PER_CELL = 2
POSES = ("frontal", "tilted left", "tilted right", "tilted up", "tilted down")
#: Once all is covered, a view is worth saving if its corners moved this far (a fraction of the image's
#: diagonal, median) from every saved view's.
NEW_VIEW_MOVE = 0.08


def _region(col: int, row: int, cols: int, rows: int) -> str:
    across = ("left", "centre", "right")[min(2, col * 3 // cols)]
    down = ("top", "middle", "bottom")[min(2, row * 3 // rows)]
    return "centre" if (across, down) == ("centre", "middle") else f"{down} {across}"


@dataclass
class Coverage:
    """One camera's (or one zoom step's) capture: ``wanted`` views of ``size`` (width, height);
    ``lens_field`` masks the pixels that see anything (a fisheye's circle); tilts past ``tilt_deg`` count
    as tilted."""

    size: tuple[int, int]
    wanted: int
    tilt_deg: float = 20.0
    lens_field: Mask | None = None
    counts: np.ndarray = field(default_factory=lambda: np.zeros((GRID[1], GRID[0]), np.int32))
    poses: set[str] = field(default_factory=set)
    saved: list[F64] = field(default_factory=list)  # each saved view's corner pixels

    def __post_init__(self) -> None:
        cols, rows = GRID
        self.usable = np.ones((rows, cols), bool)
        if self.lens_field is not None:  # a cell with no pixel of the field can never be reached
            h, w = self.lens_field.shape
            for r in range(rows):
                for c in range(cols):
                    cell = self.lens_field[
                        r * h // rows : (r + 1) * h // rows, c * w // cols : (c + 1) * w // cols
                    ]
                    self.usable[r, c] = cell.mean() > 0.2

    def pose(self, board: F64, normalised: F64) -> str:
        """``frontal`` or which way the board is turned, from its pose in the camera (PnP on the corners
        as a pinhole camera of unit focal length sees them)."""
        ok, rvec, _ = cv2.solvePnP(board.reshape(-1, 1, 3), normalised.reshape(-1, 1, 2), np.eye(3), None)
        if not ok:
            return "frontal"
        normal = cv2.Rodrigues(rvec)[0][:, 2]  # the board's z axis: away from the camera when it faces it
        across = math.degrees(math.atan2(normal[0], normal[2]))
        down = math.degrees(math.atan2(normal[1], normal[2]))
        if max(abs(across), abs(down)) < self.tilt_deg / 2:
            return "frontal"
        if abs(across) >= abs(down):
            return "tilted left" if across > 0 else "tilted right"
        return "tilted up" if down > 0 else "tilted down"

    def _cells(self, pixels: F64) -> np.ndarray:
        cols, rows = GRID
        c = np.clip((pixels[:, 0] / self.size[0] * cols).astype(int), 0, cols - 1)
        r = np.clip((pixels[:, 1] / self.size[1] * rows).astype(int), 0, rows - 1)
        counts = np.zeros((rows, cols), np.int32)
        np.add.at(counts, (r, c), 1)
        return counts

    @property
    def reached(self) -> np.ndarray:
        return (self.counts >= CORNERS_PER_CELL) | ~self.usable

    def worth(self, pixels: F64, pose: str) -> str | None:
        """Why a view with corners at ``pixels`` and ``pose`` is worth saving, or None."""
        if self.complete:
            return None
        fresh = (~self.reached & (self.counts + self._cells(pixels) >= CORNERS_PER_CELL)).sum()
        if fresh:
            return f"{fresh} new cell{'s' if fresh > 1 else ''}"
        if pose not in self.poses:
            return f"a board {pose}"
        if self.reached.all() and set(POSES) <= self.poses:
            diagonal = math.hypot(*self.size)
            nearest = min((self._distance(pixels, other) for other in self.saved), default=math.inf)
            if nearest > NEW_VIEW_MOVE * diagonal:
                return "a new view"
        return None

    @staticmethod
    def _distance(a: F64, b: F64) -> float:
        """How far apart two views' boards are: their centres' distance and their sizes' difference."""
        centres = float(np.linalg.norm(a.mean(axis=0) - b.mean(axis=0)))
        return centres + abs(float(a.std(axis=0).sum() - b.std(axis=0).sum()))

    def add(self, pixels: F64, pose: str) -> None:
        self.counts += self._cells(pixels)
        self.poses.add(pose)
        self.saved.append(pixels)

    @property
    def complete(self) -> bool:
        return len(self.saved) >= self.wanted

    def missing(self) -> list[str]:
        """What the capture still lacks, in words: image regions, then board poses."""
        cols, rows = GRID
        regions = dict.fromkeys(
            _region(c, r, cols, rows) for r in range(rows) for c in range(cols) if not self.reached[r, c]
        )
        return [f"the board in the {region}" for region in regions] + [
            f"a board {pose}" for pose in POSES if pose not in self.poses
        ]

    def grid_text(self) -> list[str]:
        """The grid as rows of ``#`` (reached), ``.`` (not yet) and blanks (outside the lens's field)."""
        return [
            "".join(
                " " if not self.usable[r, c] else "#" if self.reached[r, c] else "." for c in range(GRID[0])
            )
            for r in range(GRID[1])
        ]

    def message(self) -> dict[str, object]:
        """The state for the operator page."""
        return {
            "saved": len(self.saved),
            "wanted": self.wanted,
            "cols": GRID[0],
            "rows": GRID[1],
            "reached": self.reached.astype(int).tolist(),
            "usable": self.usable.astype(int).tolist(),
            "poses": sorted(self.poses),
            "missing": self.missing(),
            "complete": self.complete,
        }
