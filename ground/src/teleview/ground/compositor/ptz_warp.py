"""The PTZ warp: the last PTZ frame re-projected to the display attitude by its homography, into its box
of the composite, on a worker thread while the caller fills the omni (OpenCV releases the GIL)."""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import numpy as np

from teleview.common.images import Image
from teleview.ground.compositor.view import F64
from teleview.ground.predict import Box


class PtzWarp:
    """Warps on a worker thread (started by the first caller, so it runs at that thread's priority), or
    in the caller's with ``parallel`` False."""

    def __init__(self, *, parallel: bool = True) -> None:
        self.parallel = parallel
        self._worker: ThreadPoolExecutor | None = None

    def warp(self, ptz: Image, g: F64, out: Image, box: Box) -> Future[None] | None:
        """The PTZ warped into ``box`` of ``out``: on the worker thread if there is one (its future), else
        here and now (None)."""
        x0, y0, x1, y1 = box
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        m, dst = shift @ g, out[y0:y1, x0:x1]

        def warp() -> None:
            cv2.warpPerspective(ptz, m, (x1 - x0, y1 - y0), dst=dst)

        if not self.parallel:
            warp()
            return None
        if self._worker is None:  # started by the rendering thread, so it runs at that thread's priority
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ptz-warp")
        return self._worker.submit(warp)
