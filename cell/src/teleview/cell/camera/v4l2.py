"""A V4L2 stereo camera through ``cv2.VideoCapture``: either one device that delivers both halves side by
side in each frame (most USB stereo cameras), or two devices. Two devices are triggered together as far as
V4L2 allows: ``grab()`` on both first (each latches its newest buffer), then ``retrieve()`` on both, so the
halves are at most one frame interval apart; the capture time is that of the first grab. Cameras with a
hardware sync line make the halves simultaneous."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import cv2
import numpy as np

from teleview.cell.camera.base import StereoCamera, StereoCameraError, StereoPair, split


def open_v4l2(device: str) -> cv2.VideoCapture:
    return cv2.VideoCapture(device, cv2.CAP_V4L2)


class V4l2StereoCamera(StereoCamera):
    """``capture`` opens one device; tests hand in OpenCV's own file reader, the rest is the same path."""

    def __init__(
        self,
        left: str,
        right: str | None = None,
        *,
        width: int = 1280,
        height: int = 960,
        fps: float = 10.0,
        capture: Callable[[str], cv2.VideoCapture] = open_v4l2,
    ) -> None:
        self.devices = [left] if right is None else [left, right]
        self.width, self.height, self.fps = width, height, fps
        self._open = capture
        self._caps: list[cv2.VideoCapture] = []
        self._stopped = False

    def connect(self) -> None:
        self._stopped = False  # a camera stopped before reads again once reopened
        for device in self.devices:
            if device.startswith("/dev/") and not os.path.exists(device):
                self.disconnect()
                raise StereoCameraError(f"V4L2 device {device} does not exist")
            cap = self._open(device)
            if not cap.isOpened():
                cap.release()
                self.disconnect()
                raise StereoCameraError(f"cannot open V4L2 device {device}")
            width = self.width * (2 if len(self.devices) == 1 else 1)  # one device: both halves
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
            cap.set(cv2.CAP_PROP_FPS, self.fps)
            self._caps.append(cap)

    def read(self) -> StereoPair | None:
        if self._stopped or not self._caps:
            return None
        capture_ns = time.time_ns()
        for device, cap in zip(self.devices, self._caps, strict=True):
            if not cap.grab():
                raise StereoCameraError(f"V4L2 device {device} stopped delivering frames")
        images = []
        for device, cap in zip(self.devices, self._caps, strict=True):
            ok, image = cap.retrieve()
            if not ok or image is None:
                raise StereoCameraError(f"V4L2 device {device} returned an empty frame")
            images.append(np.asarray(image, np.uint8))
        if len(images) == 1:
            left, right = split(images[0])
        else:
            left, right = images
            if left.shape != right.shape:
                raise StereoCameraError(
                    f"{self.devices[0]} gives {left.shape[1]}x{left.shape[0]}, "
                    f"{self.devices[1]} {right.shape[1]}x{right.shape[0]}: the halves must match"
                )
        return StereoPair(capture_ns, left, right)

    def stop(self) -> None:
        self._stopped = True

    def disconnect(self) -> None:
        for cap in self._caps:
            cap.release()
        self._caps = []
