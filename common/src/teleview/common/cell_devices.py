"""Configuration of the servo cell's devices: the arm and the stereo camera, tagged by ``type`` as the
onboard devices are (:mod:`teleview.common.devices`); the factories import only the driver named."""

from __future__ import annotations

from typing import Annotated

import msgspec

Rate = Annotated[float, msgspec.Meta(gt=0, le=240)]


class RobotBase(msgspec.Struct, forbid_unknown_fields=True, frozen=True, tag_field="type"):
    """Settings every arm driver shares."""


class SimRobotConfig(RobotBase, frozen=True, tag="sim"):
    """The simulated arm; ``start``: its initial TCP pose (metres, rotation vector in degrees)."""

    start: tuple[float, float, float, float, float, float] = (0.4, 0.1, 0.4, 0.0, 0.0, 15.0)


class UrRobotConfig(RobotBase, frozen=True, tag="ur"):
    """A Universal Robots arm through ``ur_rtde`` at ``host``."""

    host: str = ""

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("a UR arm needs its host (type: ur, host: 192.168.0.10)")


RobotConfig = SimRobotConfig | UrRobotConfig


class StereoCameraBase(msgspec.Struct, forbid_unknown_fields=True, frozen=True, tag_field="type"):
    """Settings every stereo camera driver shares."""


class SimStereoConfig(StereoCameraBase, frozen=True, tag="sim"):
    """The simulated cell, rendered at the simulated arm's pose (from the servo state)."""


class V4l2StereoConfig(StereoCameraBase, frozen=True, tag="v4l2"):
    """One V4L2 device giving both halves side by side, or two devices (``right`` set)."""

    left: str = "/dev/video0"
    right: str | None = None
    width: Annotated[int, msgspec.Meta(ge=16, le=8192)] = 1280
    height: Annotated[int, msgspec.Meta(ge=16, le=8192)] = 960
    fps: Rate = 10.0


StereoCameraConfig = SimStereoConfig | V4l2StereoConfig


def robot_flag(text: str) -> RobotConfig:
    """``--robot``: ``sim`` or ``ur:HOST``."""
    if text == "sim":
        return SimRobotConfig()
    if text.startswith("ur:") and len(text) > 3:
        return UrRobotConfig(host=text[3:])
    raise ValueError(f"{text!r}: sim or ur:HOST")


def stereo_camera_flag(text: str) -> StereoCameraConfig:
    """``--camera``: ``sim``, ``v4l2:DEV`` (both halves side by side) or ``v4l2:LEFT,RIGHT``."""
    if text == "sim":
        return SimStereoConfig()
    devices = text[5:].split(",") if text.startswith("v4l2:") else []
    if not devices or len(devices) > 2 or not all(devices):
        raise ValueError(f"{text!r}: sim, v4l2:DEV or v4l2:LEFT,RIGHT")
    return V4l2StereoConfig(left=devices[0], right=devices[1] if len(devices) == 2 else None)
