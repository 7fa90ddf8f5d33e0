"""The stereo camera interface: a pair of images with one capture time, as seed 001's side-by-side frames.

A driver delivers pairs one by one from :meth:`StereoCamera.read`, each stamped with its capture time on
this host's clock (ns). The pair travels as one side-by-side JPEG (left half, right half), so both halves
always share that time.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    pass

Image = NDArray[np.uint8]


class StereoCameraError(RuntimeError):
    """The camera cannot be opened or stopped delivering; the message says which device and why."""


@dataclass(frozen=True)
class StereoPair:
    capture_ns: int
    left: Image
    right: Image


class StereoCamera(abc.ABC):
    """One stereo camera. Not thread-safe: one capture thread calls :meth:`read`."""

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device(s) (again, after :meth:`stop` and :meth:`disconnect`); raise
        :class:`StereoCameraError` naming them if that fails."""

    @abc.abstractmethod
    def read(self) -> StereoPair | None:
        """The next pair (blocking until it is captured); None once :meth:`stop` was called."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Make a blocked :meth:`read` return None soon (called from another thread)."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the device(s); safe to call twice."""


def side_by_side(left: Image, right: Image) -> Image:
    if left.shape != right.shape:
        raise StereoCameraError(f"the halves differ: left {left.shape}, right {right.shape}")
    return np.ascontiguousarray(np.hstack([left, right]))


def split(image: Image) -> tuple[Image, Image]:
    """The halves of a side-by-side pair."""
    if image.ndim < 2 or image.shape[1] % 2:
        raise StereoCameraError(f"a side-by-side pair needs an even width, got {image.shape[1]}")
    half = image.shape[1] // 2
    return image[:, :half], image[:, half:]
