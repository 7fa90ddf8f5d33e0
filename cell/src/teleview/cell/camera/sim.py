"""The simulated stereo camera: the :class:`~teleview.cell.sim_cell.SimCell` pair rendered at each
TCP pose the arm reports. The arm is the simulated one inside ``teleview servo``; its pose reaches the
camera in the servo state (10 Hz), so a pair is captured at each state's time, showing the arm where the
state says it was."""

from __future__ import annotations

import threading
import time

import numpy as np
from numpy.typing import NDArray

from teleview.cell.camera.base import StereoCamera, StereoPair
from teleview.cell.sim_cell import SimCell


class SimStereoCamera(StereoCamera):
    def __init__(self, cell: SimCell) -> None:
        self.cell = cell
        self._cond = threading.Condition()
        self._pose: tuple[int, NDArray[np.float64]] | None = None
        self._stopped = False

    def connect(self) -> None:
        """Nothing to open; a camera stopped before reads again."""
        with self._cond:
            self._stopped = False

    def arm_at(self, pose: NDArray[np.float64], stamp_ns: int) -> None:
        """The arm's TCP pose at ``stamp_ns`` (host clock); the next :meth:`read` renders it."""
        with self._cond:
            self._pose = (stamp_ns, np.asarray(pose, np.float64).copy())
            self._cond.notify()

    def read(self) -> StereoPair | None:
        with self._cond:
            while self._pose is None and not self._stopped:
                self._cond.wait(0.5)  # until the arm reports (or stop)
            if self._stopped or self._pose is None:
                return None
            stamp_ns, pose = self._pose
            self._pose = None
        left, right = self.cell.render(pose)
        return StereoPair(stamp_ns or time.time_ns(), left, right)

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()

    def disconnect(self) -> None:
        self.stop()
