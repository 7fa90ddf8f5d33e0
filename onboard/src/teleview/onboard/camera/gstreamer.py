"""GStreamer pipelines through ``cv2.VideoCapture`` (Jetson CSI cameras, hardware JPEG).

The pipeline must end in an ``appsink``. Capture time: the time the frame reached the appsink, which
follows exposure by the pipeline's latency (a few ms for ``nvarguscamerasrc`` on a Jetson). OpenCV
must be built with GStreamer; PyPI's OpenCV wheels are not, so on those this driver says so.
"""

from __future__ import annotations

import re
import time

import cv2
import numpy as np

from teleview.common.devices import GstreamerCamera
from teleview.onboard.camera.base import Camera, CameraError, CapturedFrame


def opencv_has_gstreamer() -> bool:
    return re.search(r"GStreamer:\s+YES", cv2.getBuildInformation()) is not None


class GstreamerCameraDriver(Camera):
    def __init__(self, name: str, config: GstreamerCamera) -> None:
        super().__init__(name)
        self.config = config
        self._cap: cv2.VideoCapture | None = None

    def connect(self) -> None:
        if "appsink" not in self.config.pipeline:
            raise CameraError(
                f"{self.name}: GStreamer pipeline must end in an appsink: {self.config.pipeline!r}"
            )
        if not opencv_has_gstreamer():
            raise CameraError(
                f"{self.name}: this OpenCV was built without GStreamer (use the system OpenCV on Jetson)"
            )
        cap = cv2.VideoCapture(self.config.pipeline, cv2.CAP_GSTREAMER)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"{self.name}: cannot start GStreamer pipeline {self.config.pipeline!r}")
        self._cap = cap

    def read(self) -> CapturedFrame | None:
        if self._cap is None:
            return None
        ok, image = self._cap.read()
        capture_ns = time.time_ns()
        if not ok or image is None:
            raise CameraError(f"{self.name}: GStreamer pipeline stopped delivering frames")
        return CapturedFrame(capture_ns, image.shape[1], image.shape[0], image=np.asarray(image, np.uint8))

    def disconnect(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
