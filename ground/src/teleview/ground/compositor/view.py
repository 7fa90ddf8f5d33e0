"""What one composite is made for: the view (the PTZ frame, its intrinsics, the attitudes at capture and
display, the omni's pose) and the prediction on its coarse grid of output pixels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import DualFisheye, KannalaBrandt
from teleview.common.geometry import Mat3, Quat
from teleview.common.images import Image
from teleview.ground.predict import InspectionPlane, ptz_homography

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
OmniModel = DualFisheye | KannalaBrandt
Fractions = tuple[float, float, float]


@dataclass
class CompositeView:
    """One composite's cameras: the PTZ frame, intrinsics, attitudes at capture and display, omni pose."""

    ptz: Image
    size: tuple[int, int]
    k_cap: F64
    k_out: F64
    r_display: Mat3
    r_capture: Mat3
    q_display: Quat
    q_capture: Quat
    extrapolated_s: float
    clamped: bool
    r_wo: Mat3 = field(default_factory=lambda: np.eye(3))
    centre_o: F64 = field(default_factory=lambda: np.zeros(3))
    #: The PTZ's centre when it captured the frame, from its centre at display time (world, m): the
    #: vehicle's motion in between. With a ``plane`` at a finite distance the PTZ is moved through it.
    centre_capture: F64 = field(default_factory=lambda: np.zeros(3))
    plane: InspectionPlane | None = None

    @property
    def homography(self) -> F64:
        """Captured PTZ pixels to their place at display time (through the plane if the vehicle moved)."""
        moved = self.plane is not None and bool(np.any(self.centre_capture))
        return ptz_homography(
            self.k_out,
            self.r_display,
            self.r_capture,
            self.k_cap,
            centres=(self.centre_capture, np.zeros(3)) if moved else None,
            plane=self.plane if moved else None,
        )


@dataclass(frozen=True)
class Motion:
    """Where the vehicle was when each camera captured its picture, from the PTZ's centre at display time
    (world, m): the PTZ's centre at its capture, and the vehicle's (the omni's offset added to it) at the
    omni's. The view is then moved through the inspection plane, not only turned."""

    ptz_capture: tuple[float, float, float]
    omni_capture: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The plane to move through, its distance from the PTZ's centre at display (a rangefinder's);
    #: None: the compositor's configured plane.
    plane: InspectionPlane | None = None


@dataclass(frozen=True)
class Coarse:
    """The prediction on the coarse output grid: PTZ weight, omni pixel, validity and lens."""

    grid: F64
    weight: F64
    omni_uv: F64
    omni_ok: NDArray[np.bool_]
    lens: NDArray[np.int8]
