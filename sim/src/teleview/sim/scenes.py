"""Simulated scenes with a picture on the inspection plane: a calibration board, a study's task."""

from __future__ import annotations

import math

import cv2

from teleview.common.board import Board
from teleview.common.images import Image, as_image
from teleview.sim.world import Plane, World, default_texture

#: A study task's picture on the plane: metres per pixel (the line is long, the bullseye small).
TASK_MPP = {"tracking": 0.004, "acquisition": 0.002}

#: The board picture's resolution in the simulated scene: pixels per square.
BOARD_PX_PER_SQUARE = 80


def picture_world(
    picture: Image, *, metres_per_px: float, distance_m: float, yaw_deg: float = 0.0, pitch_deg: float = 0.0
) -> World:
    """The built-in scene with ``picture`` (``metres_per_px``) on a plane facing the rig ``distance_m`` away
    in the direction ``yaw_deg``/``pitch_deg`` (FRD: pitch up positive); the panorama everywhere else."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    normal = (math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch))
    plane = Plane(normal=normal, distance_m=distance_m, metres_per_px=metres_per_px)
    return World(panorama=default_texture(), plane=plane, plane_texture=as_image(picture))


def board_world(board: Board, *, distance_m: float, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> World:
    """The built-in scene with a calibration ``board`` on a plane facing the rig (:func:`picture_world`)."""
    picture = as_image(cv2.cvtColor(board.image(BOARD_PX_PER_SQUARE), cv2.COLOR_GRAY2BGR))
    return picture_world(picture, metres_per_px=board.square_m / BOARD_PX_PER_SQUARE, distance_m=distance_m,
                         yaw_deg=yaw_deg, pitch_deg=pitch_deg)  # fmt: skip


def task_world(task: str, *, distance_m: float) -> World:
    """The built-in scene with a study's task (``tracking``: the stepped line; ``acquisition``: the
    bullseye), in the default sizes, on a plane ``distance_m`` straight ahead."""
    from teleview.common.study_tasks import (  # noqa: PLC0415 - drawn only for a study's scene
        AcquisitionTask,
        TrackingTask,
        acquisition_picture,
        tracking_picture,
    )

    mpp = TASK_MPP[task]
    picture = (
        tracking_picture(TrackingTask(), mpp)
        if task == "tracking"
        else acquisition_picture(AcquisitionTask(), mpp)
    )
    return picture_world(as_image(picture), metres_per_px=mpp, distance_m=distance_m)
