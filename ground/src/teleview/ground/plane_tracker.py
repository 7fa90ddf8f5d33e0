"""The inspection plane's distance measured live, from the PTZ's own motion (:mod:`.plane_depth`).

The display offers each PTZ picture it shows; a few a second are kept small (grey, :data:`WORK_WIDTH`
wide) for a few seconds. On a thread of its own, twice a second, the tracker sweeps the newest against
pictures taken :data:`BASELINES_S` before it, at the attitudes the history gives (the IMU's samples
averaged) and the centres the position history gives, around the plane the prediction uses (the
rangefinder's, or the configured one). The plane it finds is fixed in the world (``n . X = D``); the
display takes it in place of the prior when the two disagree by more than the sweep can tell
(:data:`~.plane_depth.AGREE`): a rangefinder that lies, or a configured distance that is wrong.
"""

from __future__ import annotations

import bisect
import dataclasses
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

from teleview.common.cameras import ZoomPinhole
from teleview.common.geometry import optical_rotation
from teleview.common.images import Image, as_image
from teleview.ground.compositor import Frame, Motion
from teleview.ground.history import NS, AttitudeHistory, HistoryError
from teleview.ground.plane_depth import AGREE, ATTITUDE_SMOOTH_NS, WORK_WIDTH, SweepPicture, sweep_planes
from teleview.ground.positions import PositionHistory
from teleview.ground.predict import InspectionPlane

#: How long before the newest picture the others were taken (s): the nearest kept to each.
BASELINES_S = (0.6, 0.8, 1.0)
KEEP_S = 2.5
#: A picture is kept at most this often (s).
KEEP_EVERY_S = 0.1
#: A measured plane is used this long after the newest picture it was measured on (s).
FRESH_S = 2.0


@dataclass(frozen=True)
class _Kept:
    capture_ns: int
    grey: Image
    focal_mm: float
    size: tuple[int, int]  # the picture's size when it was shown (its intrinsics are for that)


@dataclass(frozen=True)
class Measured:
    """The plane ``n . X = offset_m`` (world) the sweep found, and the newest picture's capture time."""

    normal: tuple[float, float, float]
    offset_m: float
    capture_ns: int


class PlaneTracker:
    def __init__(
        self, model: ZoomPinhole, history: AttitudeHistory, positions: PositionHistory, plane: InspectionPlane
    ) -> None:
        self.model, self.history, self.positions, self.plane = model, history, positions, plane
        self._kept: list[_Kept] = []
        self._lock = threading.Lock()
        self.measured: Measured | None = None
        self.sweeps = 0
        self.fits = 0

    def offer(self, frame: Frame) -> None:
        """A PTZ picture shown (the render thread): kept small, a few a second, for a few seconds."""
        if frame.focal_mm is None:
            return
        with self._lock:
            if self._kept and frame.capture_ns - self._kept[-1].capture_ns < KEEP_EVERY_S * NS:
                return
        h, w = frame.image.shape[:2]
        small = cv2.resize(
            frame.image, (WORK_WIDTH, max(8, round(h * WORK_WIDTH / w))), interpolation=cv2.INTER_AREA
        )
        grey = as_image(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY) if small.ndim == 3 else small)
        with self._lock:
            self._kept.append(_Kept(frame.capture_ns, grey, frame.focal_mm, (w, h)))
            self._kept = [k for k in self._kept if frame.capture_ns - k.capture_ns <= KEEP_S * NS]

    def loop(self, stop: threading.Event, period_s: float = 0.5) -> None:
        """Measure every ``period_s`` until ``stop``."""
        while not stop.wait(period_s):
            self.measure(time.time_ns())

    def _picture(self, kept: _Kept) -> SweepPicture:
        # The intrinsics of the small picture kept (pixel centres kept consistent).
        sx, sy = kept.grey.shape[1] / kept.size[0], kept.grey.shape[0] / kept.size[1]
        k = self.model.intrinsics(kept.focal_mm, kept.size)
        k_small = np.array(
            [
                [k[0, 0] * sx, 0.0, (k[0, 2] + 0.5) * sx - 0.5],
                [0.0, k[1, 1] * sy, (k[1, 2] + 0.5) * sy - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
        r = optical_rotation(self.history.smoothed(kept.capture_ns, ATTITUDE_SMOOTH_NS))
        return SweepPicture(kept.grey, k_small, r, self.positions.at(kept.capture_ns))

    def measure(self, now_ns: int) -> Measured | None:
        """One sweep of the newest picture against the older ones; what it found (None: nothing)."""
        with self._lock:
            kept = list(self._kept)
        if len(kept) < 2:
            return None
        newest = kept[-1]
        times = [k.capture_ns for k in kept]
        chosen: set[int] = set()
        for b in BASELINES_S:
            i = bisect.bisect_left(times, newest.capture_ns - round(b * NS))
            if i < len(kept) - 1 and newest.capture_ns - kept[i].capture_ns >= 0.4 * NS:
                chosen.add(i)
        olders = [kept[i] for i in sorted(chosen)]
        motion, _ = self.positions.motion(
            ptz_capture_ns=newest.capture_ns,
            omni_capture_ns=None,
            display_ns=newest.capture_ns,
            plane=self.plane,
            now_ns=now_ns,
        )
        if not olders or motion is None or motion.plane is None:
            return None
        try:
            newer = self._picture(newest)
            pictures = [self._picture(k) for k in olders]
        except HistoryError:
            return None
        self.sweeps += 1
        prior = motion.plane
        fit = sweep_planes(pictures, newer, prior, width=newest.grey.shape[1])
        if fit is None:
            return None
        n = np.asarray(prior.normal, np.float64)
        self.fits += 1
        self.measured = Measured(prior.normal, fit.distance_m + float(n @ newer.centre), newest.capture_ns)
        return self.measured

    def apply(self, motion: Motion | None, display_ns: int, why: str) -> tuple[Motion | None, str]:
        """``motion`` with the measured plane in place of its own where they disagree by more than
        :data:`AGREE` (and ``why`` says so); as it is without a fresh measurement."""
        m = self.measured
        if motion is None or motion.plane is None or m is None or display_ns - m.capture_ns > FRESH_S * NS:
            return motion, why
        try:
            centre = self.positions.at(display_ns)
        except HistoryError:
            return motion, why
        distance = m.offset_m - float(np.asarray(m.normal) @ centre)
        if not distance > 0 or abs(distance - motion.plane.distance_m) <= AGREE * motion.plane.distance_m:
            return motion, why
        plane = InspectionPlane(normal=m.normal, distance_m=distance)
        return dataclasses.replace(motion, plane=plane), f"{why}, corrected by parallax"
