"""The camera rig: the PTZ camera on the gimbal and the omni camera fixed on the body, with extrinsics.

The PTZ camera's centre is the body origin (the gimbal's rotation centre); the omni camera sits at
``t_bo_m`` in the body (FRD, metres) with its front lens turned by ``ypr_deg`` from the body's forward axis.
The example rig follows the seed: the PTZ is at ``o_t_p = [12.7, 152, 267]`` mm in the omni's optical frame,
so with the lens facing forward ``t_bo = -R_bo @ o_t_p = [-0.267, -0.0127, -0.152]`` m.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import msgspec
import numpy as np

from teleview.common.cameras import DualFisheye, KannalaBrandt, ZoomPinhole, ZoomStep, insta360_air_lens
from teleview.common.config import UsageError, load_yaml, overlay
from teleview.common.devices import OnboardConfig
from teleview.common.geometry import R_BODY_OPTICAL, quat_from_euler, quat_to_matrix
from teleview.common.keys import check_id
from teleview.common.sections import GroundConfig, OperatorConfig, ServoConfig, StereoSourceConfig

Positive = Annotated[float, msgspec.Meta(gt=0)]
PositiveInt = Annotated[int, msgspec.Meta(gt=0, le=16384)]
Vec3 = tuple[float, float, float]

_AIR = insta360_air_lens()
SEED_O_T_P_M: Vec3 = (0.0127, 0.152, 0.267)
OMNI_MODELS = ("dual_fisheye", "fisheye")


class ZoomStepConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """One calibrated zoom step (``teleview calibrate ptz``): the zoom command, the intrinsics there in
    native pixels, and OpenCV's distortion (k1, k2, p1, p2, k3; recorded, not yet undone by the ground)."""

    zoom_mm: Positive
    fx: Positive
    fy: Positive
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)


class PtzConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The PTZ camera (seed Table 1: 1920x1080, 3 µm pixels, 5-50 mm). With ``zoom_table`` the
    intrinsics come from the calibration instead of the focal length and pixel size."""

    width: PositiveInt = 1920
    height: PositiveInt = 1080
    pixel_size_um: Positive = 3.0
    focal_min_mm: Positive = 5.0
    focal_max_mm: Positive = 50.0
    zoom_table: tuple[ZoomStepConfig, ...] = ()

    def __post_init__(self) -> None:
        if self.focal_max_mm < self.focal_min_mm:
            raise ValueError(f"focal_max_mm {self.focal_max_mm} is below focal_min_mm {self.focal_min_mm}")
        self.model()  # a calibrated table must be usable: two or more increasing zoom steps

    def model(self) -> ZoomPinhole:
        steps = tuple(ZoomStep(s.zoom_mm, s.fx, s.fy, s.cx, s.cy) for s in self.zoom_table)
        return ZoomPinhole(
            self.width, self.height, self.pixel_size_um, self.focal_min_mm, self.focal_max_mm, steps
        )


class LensConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """One Kannala-Brandt lens: intrinsics in pixels of its own image, ``k`` as in ``cv2.fisheye``."""

    fx: Positive = _AIR.fx
    fy: Positive = _AIR.fy
    cx: float = _AIR.cx
    cy: float = _AIR.cy
    k: tuple[float, float, float, float] = _AIR.k
    width: PositiveInt = _AIR.width
    height: PositiveInt = _AIR.height
    max_fov_deg: Annotated[float, msgspec.Meta(gt=0, lt=360)] = 2 * _AIR.max_theta_deg

    def __post_init__(self) -> None:
        self.model()  # the lens must be usable: a monotonic distortion over its field

    def model(self) -> KannalaBrandt:
        return KannalaBrandt(
            fx=self.fx,
            fy=self.fy,
            cx=self.cx,
            cy=self.cy,
            k=self.k,
            width=self.width,
            height=self.height,
            max_theta_deg=self.max_fov_deg / 2,
        )


class OmniConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The omni camera: one fisheye or two back to back (Insta360 Air: 3008x1504), and its extrinsics."""

    model: str = "dual_fisheye"
    front: LensConfig = LensConfig()
    back: LensConfig | None = None
    back_tilt_deg: Vec3 = (0.0, 0.0, 0.0)  # the back lens away from exactly behind: rotation vector, °
    ypr_deg: Vec3 = (0.0, 0.0, 0.0)
    t_bo_m: Vec3 = (-SEED_O_T_P_M[2], -SEED_O_T_P_M[0], -SEED_O_T_P_M[1])

    def __post_init__(self) -> None:
        if self.model not in OMNI_MODELS:
            raise ValueError(f"model {self.model!r} is not one of {', '.join(OMNI_MODELS)}")

    def camera(self) -> DualFisheye | KannalaBrandt:
        if self.model == "fisheye":
            return self.front.model()
        return DualFisheye(
            front=self.front.model(), back=(self.back or self.front).model(), back_tilt_deg=self.back_tilt_deg
        )

    def r_bo(self) -> np.ndarray:
        """Rotation of the omni optical frame {o} in the body."""
        yaw, pitch, roll = (math.radians(a) for a in self.ypr_deg)
        return quat_to_matrix(quat_from_euler(yaw, pitch, roll)) @ R_BODY_OPTICAL

    def t_bo(self) -> np.ndarray:
        return np.array(self.t_bo_m, dtype=np.float64)


class RigConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A vehicle's camera rig, and each service's section (:mod:`teleview.common.sections`). The
    defaults are seed 000's rig."""

    vehicle: str = "uav1"
    ptz: PtzConfig = PtzConfig()
    omni: OmniConfig = OmniConfig()
    onboard: OnboardConfig = OnboardConfig()
    operator: OperatorConfig = OperatorConfig()
    ground: GroundConfig = GroundConfig()
    servo: ServoConfig = ServoConfig()
    stereo_source: StereoSourceConfig = StereoSourceConfig()

    def __post_init__(self) -> None:
        check_id(self.vehicle)
        check_id(self.servo.cell)
        check_id(self.stereo_source.cell)
        limits = self.onboard.limits
        most = min(limits.yaw_rate_deg_s, limits.pitch_rate_deg_s)
        if self.operator.full_stick_deg_s > most:
            raise ValueError(
                f"operator.full_stick_deg_s {self.operator.full_stick_deg_s:g} is beyond the onboard rate "
                f"limits (onboard.limits: {limits.yaw_rate_deg_s:g} yaw, {limits.pitch_rate_deg_s:g} pitch)"
            )


def load_rig(path: str | Path | None) -> RigConfig:
    """The rig in ``path``, or the default (simulated seed) rig when ``path`` is None."""
    return RigConfig() if path is None else load_yaml(path, RigConfig)


#: The sections whose service serves a cell (``--id`` names the cell), not the vehicle.
CELL_SECTIONS = ("servo", "stereo_source")


def rig_for_command(args: Any, section: str | None = None) -> RigConfig:
    """The rig in ``--config`` (or the built-in one) with the command's flags put over its ``section``
    (fields named after the flags; :func:`~teleview.common.config.overlay`) and ``--id`` over the
    vehicle's id, or the cell's for a cell's service."""
    path = getattr(args, "config", None)
    rig = load_rig(path)
    changes: dict[str, Any] = {}
    if section is not None:
        changes[section] = overlay(
            getattr(rig, section), args, name=f"{path or 'the built-in rig'}: {section}"
        )
    ident = getattr(args, "id", None)
    if ident is not None:
        try:
            check_id(ident)
        except ValueError as exc:
            raise UsageError(f"--id: {exc}") from None
        if section in CELL_SECTIONS:
            changes[section] = msgspec.structs.replace(changes[section], cell=ident)
        else:
            changes["vehicle"] = ident
    return msgspec.structs.replace(rig, **changes) if changes else rig
