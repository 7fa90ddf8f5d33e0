"""The camera interface every driver implements, and the factory that picks a driver by config type.

A driver delivers frames one by one from :meth:`Camera.read`, each stamped with its capture time on this
host's clock (ns) as close to exposure as the driver can tell (each driver documents how). Frames come
decoded (``image``), as the JPEG the device produced (``jpeg``), or as one H.264/H.265 access unit a
hardware encoder or a recording produced (``coded``, in ``codec``); a JPEG or access unit in the stream's
own encoding is passed on untouched.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import TYPE_CHECKING

from teleview.common.annexb import VideoCodec
from teleview.common.images import Image

if TYPE_CHECKING:
    pass


class CameraError(RuntimeError):
    """The camera cannot be opened or stopped delivering; the message says which device and why."""


@dataclass(frozen=True)
class CapturedFrame:
    capture_ns: int
    width: int
    height: int
    image: Image | None = None
    jpeg: bytes | None = None
    focal_mm: float | None = None
    coded: bytes | None = None
    codec: VideoCodec | None = None
    #: The simulator's true pointing for this picture (w, x, y, z): what a test renders to compare with.
    sim_q: tuple[float, float, float, float] | None = None


class Camera(abc.ABC):
    """One camera. Not thread-safe: one capture thread calls :meth:`read`."""

    def __init__(self, name: str) -> None:
        self.name = name

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device; raise :class:`CameraError` naming it if that fails."""

    @abc.abstractmethod
    def read(self) -> CapturedFrame | None:
        """The next frame (blocking until it is captured); None when the camera has been stopped."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the device; safe to call twice."""

    def request_keyframe(self) -> bool:
        """A camera that codes its own stream: make its next access unit a keyframe. False: it cannot."""
        return False

    def set_bitrate(self, bitrate_bps: int) -> bool:
        """A camera that codes its own stream: code at this rate from now. False: it cannot."""
        del bitrate_bps
        return False

    def stop(self) -> None:  # noqa: B027 - optional hook: drivers that block in read() override it
        """Make a blocked :meth:`read` return soon (called from another thread)."""
