"""The simulated stereo camera: the :class:`~teleview.cell.sim_cell.SimCell` pair rendered at each
TCP pose the arm reports. The arm is the simulated one inside ``teleview servo``; its pose reaches the
camera in the servo state (10 Hz), so a pair is captured at each state's time, showing the arm where the
state says it was."""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from teleview.cell.camera.base import StereoCamera, StereoPair
from teleview.cell.sim_cell import SimCell
from teleview.common.handoff import Latest


class SimStereoCamera(StereoCamera):
    def __init__(self, cell: SimCell) -> None:
        self.cell = cell
        self._pose: Latest[tuple[int, NDArray[np.float64]]] = Latest()  # the newest the arm reported

    def connect(self) -> None:
        """Nothing to open; a camera stopped before reads again."""
        self._pose.reopen()

    def arm_at(self, pose: NDArray[np.float64], stamp_ns: int) -> None:
        """The arm's TCP pose at ``stamp_ns`` (host clock); the next :meth:`read` renders it."""
        self._pose.put((stamp_ns, np.asarray(pose, np.float64).copy()))

    def read(self) -> StereoPair | None:
        """A pair at the newest pose not rendered yet, once the arm reports one; None once stopped."""
        taken = self._pose.take()
        if taken is None:
            return None
        stamp_ns, pose = taken
        left, right = self.cell.render(pose)
        return StereoPair(stamp_ns or time.time_ns(), left, right)

    def stop(self) -> None:
        self._pose.close()

    def disconnect(self) -> None:
        self.stop()
