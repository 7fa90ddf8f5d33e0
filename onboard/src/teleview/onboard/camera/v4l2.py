"""V4L2 cameras through ``cv2.VideoCapture``.

When the device delivers MJPEG the compressed frame is taken as is (``CAP_PROP_CONVERT_RGB`` off) and
passed on without decoding and re-encoding. Capture time: V4L2 stamps each buffer on the kernel's
monotonic clock at the start of exposure or at end of frame, depending on the driver; OpenCV exposes it
as ``CAP_PROP_POS_MSEC``, which is mapped onto this host's clock. When the driver gives no stamp, the time
``grab()`` returned is used.
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np

from teleview.common.devices import V4l2Camera
from teleview.onboard.camera.base import Camera, CameraError, CapturedFrame


def _fourcc(code: str) -> int:
    if len(code) != 4:
        raise CameraError(f"fourcc {code!r} must be four characters, such as MJPG")
    return int(cv2.VideoWriter.fourcc(*code))


class V4l2CameraDriver(Camera):
    def __init__(self, name: str, config: V4l2Camera) -> None:
        super().__init__(name)
        self.config = config
        self._cap: cv2.VideoCapture | None = None
        self._mjpeg = False

    def connect(self) -> None:
        device = self.config.device
        if device.startswith("/dev/") and not os.path.exists(device):
            raise CameraError(f"{self.name}: V4L2 device {device} does not exist")
        cap = cv2.VideoCapture(device, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"{self.name}: cannot open V4L2 device {device}")
        cap.set(cv2.CAP_PROP_FOURCC, _fourcc(self.config.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.config.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.config.height)
        cap.set(cv2.CAP_PROP_FPS, self.config.fps)
        self._mjpeg = self.config.fourcc == "MJPG"
        if self._mjpeg:
            cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        self._cap = cap

    def read(self) -> CapturedFrame | None:
        cap = self._cap
        if cap is None:
            return None
        if not cap.grab():
            raise CameraError(f"{self.name}: V4L2 device {self.config.device} stopped delivering frames")
        grabbed_ns = time.time_ns()
        stamp_ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        capture_ns = grabbed_ns
        if stamp_ms > 0:  # kernel monotonic stamp of the buffer, mapped to the host clock
            age_ns = time.monotonic_ns() - int(stamp_ms * 1e6)
            if 0 <= age_ns < 1_000_000_000:
                capture_ns = time.time_ns() - age_ns
        ok, data = cap.retrieve()
        if not ok or data is None:
            raise CameraError(f"{self.name}: V4L2 device {self.config.device} returned an empty frame")
        width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if (
            self._mjpeg
            and data.ndim <= 2
            and data.shape[0] * (data.shape[1] if data.ndim == 2 else 1) < width * height
        ):
            return CapturedFrame(capture_ns, width, height, jpeg=np.asarray(data).tobytes())
        return CapturedFrame(capture_ns, data.shape[1], data.shape[0], image=np.asarray(data, np.uint8))

    def disconnect(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
