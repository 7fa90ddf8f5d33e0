"""Calibration boards and finding them in a view: ChArUco (``cv2.aruco``; each corner knows its id, so a
board seen in part still counts) and a plain chessboard (every inner corner must be seen).

A board's points are in its own frame, metres, z = 0; a view's detection pairs each found corner with
its board point."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from teleview.common.cameras import F64

#: The ArUco dictionary of teleview's ChArUco boards.
DICTIONARY = cv2.aruco.DICT_5X5_250


class BoardError(ValueError):
    """A board specification that cannot be used; the message names it."""


@dataclass(frozen=True)
class Board:
    """``kind`` ``charuco`` or ``chessboard``; ``squares`` across and down; ``square_m`` a square's side;
    ``marker_m`` a ChArUco marker's side."""

    kind: Literal["charuco", "chessboard"] = "charuco"
    squares: tuple[int, int] = (9, 6)
    square_m: float = 0.04
    marker_m: float = 0.03

    @classmethod
    def parse(cls, text: str) -> Board:
        """``charuco:9x6,0.04,0.03`` or ``chessboard:9x6,0.04`` (squares, square side m, marker side m)."""
        kind, _, rest = text.partition(":")
        try:
            size, *sides = rest.split(",")
            across, down = (int(n) for n in size.lower().split("x"))
            values = [float(s) for s in sides]
        except ValueError:
            raise BoardError(
                f"board {text!r}: expected charuco:9x6,0.04,0.03 or chessboard:9x6,0.04"
            ) from None
        if kind not in ("charuco", "chessboard") or len(values) != (2 if kind == "charuco" else 1):
            raise BoardError(f"board {text!r}: expected charuco:9x6,0.04,0.03 or chessboard:9x6,0.04")
        if across < 3 or down < 3 or any(v <= 0 for v in values):
            raise BoardError(f"board {text!r}: at least 3x3 squares, sides above 0")
        if kind == "charuco" and values[1] >= values[0]:
            raise BoardError(f"board {text!r}: the marker must be smaller than its square")
        return cls(kind, (across, down), values[0], values[1] if kind == "charuco" else 0.0)  # type: ignore[arg-type]

    @property
    def text(self) -> str:
        """The board as :meth:`parse` reads it."""
        size = f"{self.kind}:{self.squares[0]}x{self.squares[1]},{self.square_m:g}"
        return f"{size},{self.marker_m:g}" if self.kind == "charuco" else size

    def _charuco(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(DICTIONARY)
        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m, dictionary)

    def points(self) -> F64:
        """The inner corners in the board's frame (N, 3), in the order detections index them."""
        if self.kind == "charuco":
            return np.asarray(self._charuco().getChessboardCorners(), np.float64).reshape(-1, 3)
        across, down = self.squares[0] - 1, self.squares[1] - 1
        grid = np.mgrid[0:across, 0:down].T.reshape(-1, 2).astype(np.float64) * self.square_m
        return np.column_stack([grid + self.square_m, np.zeros(len(grid))])

    def image(self, px_per_square: int = 80) -> np.ndarray:
        """The board as a picture (white margin of one square), for printing or rendering."""
        width, height = (n * px_per_square for n in self.squares)
        if self.kind == "charuco":
            inner = self._charuco().generateImage((width, height), marginSize=0)
        else:
            cells = np.indices((self.squares[1], self.squares[0])).sum(axis=0) % 2
            inner = np.kron(1 - cells, np.ones((px_per_square, px_per_square))).astype(np.uint8) * 255
        return cv2.copyMakeBorder(inner, *(px_per_square,) * 4, cv2.BORDER_CONSTANT, value=255)

    def detect(self, grey: np.ndarray) -> tuple[np.ndarray, F64] | None:
        """The corner indices found in ``grey`` and their pixels (refined to sub-pixel), or None."""
        if self.kind == "charuco":
            corners, ids, _, _ = cv2.aruco.CharucoDetector(self._charuco()).detectBoard(grey)
            if ids is None or len(ids) < 6:
                return None
            return ids.reshape(-1).astype(np.int64), np.asarray(corners, np.float64).reshape(-1, 2)
        pattern = (self.squares[0] - 1, self.squares[1] - 1)
        found, corners = cv2.findChessboardCornersSB(grey, pattern, flags=cv2.CALIB_CB_ACCURACY)
        if not found:
            return None
        return np.arange(pattern[0] * pattern[1]), np.asarray(corners, np.float64).reshape(-1, 2)
