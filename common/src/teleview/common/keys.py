"""Zenoh key expressions (design §2). ``{v}`` is the vehicle or cell id."""

from __future__ import annotations

import re

_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_id(vehicle: str) -> str:
    """A vehicle or cell id usable as one key chunk (letters, digits, ``_`` and ``-``)."""
    if not _ID.match(vehicle):
        raise ValueError(f"id {vehicle!r} must be 1-64 letters, digits, '_' or '-'")
    return vehicle


def _key(entity: str, *path: str) -> str:
    """``teleview/{entity}/{path...}``, the entity's id checked."""
    return "/".join(("teleview", check_id(entity), *path))


#: What a camera's frames may be coded as; each travels on a key of its own.
CODECS = ("jpeg", "h264", "hevc")


def camera(vehicle: str, name: str, codec: str = "jpeg") -> str:
    """``teleview/{v}/cam/{ptz|omni}/{jpeg|h264|hevc}``"""
    if codec not in CODECS:
        raise ValueError(f"unknown codec {codec!r} (one of {', '.join(CODECS)})")
    return _key(vehicle, "cam", name, codec)


def keyframe_request(vehicle: str, name: str) -> str:
    """``teleview/{v}/cam/{ptz|omni}/keyframe``: the ground asks for an IDR picture now."""
    return _key(vehicle, "cam", name, "keyframe")


#: The ground's two views of a vehicle: the predictive composite and the plain delayed PTZ picture.
VIEWS = ("composite", "delayed")


def view(vehicle: str, name: str = "composite") -> str:
    """``teleview/{v}/view/{composite|delayed}``: what the ground shows, as JPEG frames."""
    if name not in VIEWS:
        raise ValueError(f"unknown view {name!r} (one of {', '.join(VIEWS)})")
    return _key(vehicle, "view", name)


#: What the ground sends a page that composes the view itself (design §8), besides the cameras' video.
PAGE = ("pose", "picture", "cameras")


def page(vehicle: str, name: str) -> str:
    """``teleview/{v}/page/{pose|picture|cameras}``: the attitude to show, each picture's capture
    rotation once due, the omni's model (:class:`~teleview.common.messages.PagePose` and the rest)."""
    if name not in PAGE:
        raise ValueError(f"unknown page key {name!r} (one of {', '.join(PAGE)})")
    return _key(vehicle, "page", name)


def display_delay(vehicle: str) -> str:
    """``teleview/{v}/display/delay``: the ground's display delay, set while it runs (a study's runs)."""
    return _key(vehicle, "display", "delay")


def calibration(vehicle: str) -> str:
    """``teleview/{v}/calibrate/coverage``: what a live calibration capture has and still lacks (JSON)."""
    return _key(vehicle, "calibrate", "coverage")


def prefix(entity: str) -> str:
    """``teleview/{entity}``: what every key of a vehicle or cell starts with (the router's rules)."""
    return _key(entity)


def everything(vehicle: str) -> str:
    """``teleview/{v}/**``: every key of one vehicle or cell (what a recording takes)."""
    return _key(vehicle, "**")


def gimbal_attitude(vehicle: str) -> str:
    return _key(vehicle, "gimbal", "attitude")


def body_attitude(vehicle: str) -> str:
    return _key(vehicle, "body", "attitude")


def body_pose(vehicle: str) -> str:
    """``teleview/{v}/body/pose``: the vehicle's position, velocity and rangefinder (beside its attitude on
    ``body/attitude``, which recordings made before it carry alone)."""
    return _key(vehicle, "body", "pose")


def gimbal_cmd(vehicle: str) -> str:
    return _key(vehicle, "gimbal", "cmd")


def link_feedback(vehicle: str) -> str:
    """The ground's reception report, which the onboard service fits its video to."""
    return _key(vehicle, "link", "feedback")


def clock(vehicle: str) -> str:
    return _key(vehicle, "clock")


def health(vehicle: str, service: str) -> str:
    """``teleview/{v}/health/{service}``: the service's liveliness token and its periodic stats."""
    return _key(vehicle, "health", service)


def stereo(cell: str) -> str:
    """``teleview/{c}/stereo/jpeg``: the side-by-side stereo pair."""
    return _key(cell, "stereo", "jpeg")


def servo_pose(cell: str) -> str:
    """The TCP pose vision measured (late by the vision dead time)."""
    return _key(cell, "servo", "pose")


def servo_state(cell: str) -> str:
    return _key(cell, "servo", "state")


def servo_cmd(cell: str) -> str:
    return _key(cell, "servo", "cmd")
