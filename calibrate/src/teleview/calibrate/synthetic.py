"""Calibration views rendered from a known camera, where the truth is known: a board at random poses
across the lens's field, seen through the camera model (each pixel's ray met with the board's plane),
with sensor noise and a little blur."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from teleview.common.board import Board
from teleview.common.cameras import F64, KannalaBrandt, Mask, homogeneous, pinhole_rays, pixel_grid

#: The board picture's resolution: pixels per square.
TEXTURE_PX = 60


class RayCamera(Protocol):
    """What a view is rendered through: an image size and each pixel's ray."""

    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    def unproject(self, pixels: F64) -> tuple[F64, Mask]: ...


@dataclass(frozen=True)
class Pinhole:
    """A pinhole camera with OpenCV's distortion (k1, k2, p1, p2, k3): the PTZ at one zoom, a stereo
    camera."""

    k: F64
    dist: F64
    width: int
    height: int

    def unproject(self, pixels: F64) -> tuple[F64, Mask]:
        """Rays (z = 1) through ``pixels`` (..., 2), all valid."""
        if not np.any(self.dist):
            return pinhole_rays(self.k, pixels), np.ones(pixels.shape[:-1], np.bool_)
        flat = np.ascontiguousarray(pixels, np.float64).reshape(-1, 1, 2)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        normal = cv2.undistortPoints(flat, self.k, self.dist, None, None, None, criteria)
        rays = homogeneous(np.asarray(normal, np.float64).reshape(pixels.shape))
        return rays, np.ones(pixels.shape[:-1], np.bool_)


@dataclass(frozen=True)
class BoardView:
    """A rendered view and the board pose it was rendered at (board -> camera)."""

    image: np.ndarray
    rotation: F64
    translation: F64


def _rotation_towards(direction: F64, tilt_rad: tuple[float, float], roll_rad: float) -> F64:
    """Board axes: z along ``direction`` (away from the camera) tilted, x and y across, rolled."""
    z = direction / np.linalg.norm(direction)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    base = np.column_stack([x, y, z])
    tilt, _ = cv2.Rodrigues(np.array([tilt_rad[0], tilt_rad[1], roll_rad]))
    return np.asarray(base @ tilt, np.float64)


def random_poses(
    lens: KannalaBrandt, board: Board, count: int, rng: np.random.Generator
) -> list[tuple[F64, F64]]:
    """``count`` board poses whose centres spread over the lens's field (out to 92 % of its half angle),
    at 0.25-0.6 m, tilted up to 35° and rolled at random."""
    width, height = (n * board.square_m for n in board.squares)
    poses = []
    for _ in range(count):
        theta = math.radians(lens.max_theta_deg) * 0.92 * math.sqrt(rng.uniform(0, 1))  # even over the field
        phi = rng.uniform(0, 2 * math.pi)
        direction = np.array(
            [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]
        )
        rotation = _rotation_towards(
            direction, tuple(rng.uniform(-0.6, 0.6, 2)), rng.uniform(-math.pi, math.pi)
        )
        centre = direction * rng.uniform(0.25, 0.6)
        poses.append((rotation, centre - rotation @ np.array([width / 2, height / 2, 0.0])))
    return poses


def pinhole_poses(
    camera: Pinhole,
    board: Board,
    count: int,
    rng: np.random.Generator,
    *,
    fill: tuple[float, float] = (0.6, 0.95),
) -> list[tuple[F64, F64]]:
    """``count`` board poses in front of a pinhole camera: centres over the middle 70 % of the image, the
    board across ``fill`` of the image's width, tilted up to 40° and rolled up to 30°."""
    width, height = (n * board.square_m for n in board.squares)
    poses = []
    for _ in range(count):
        pixel = np.array([camera.width, camera.height]) * (0.5 + rng.uniform(-0.35, 0.35, 2))
        ray, _ = camera.unproject(pixel.reshape(1, 2))
        direction = ray[0] / np.linalg.norm(ray[0])
        distance = camera.k[0, 0] * width / (rng.uniform(*fill) * camera.width)
        rotation = _rotation_towards(direction, tuple(rng.uniform(-0.7, 0.7, 2)), rng.uniform(-0.5, 0.5))
        centre = direction * distance
        poses.append((rotation, centre - rotation @ np.array([width / 2, height / 2, 0.0])))
    return poses


class Renderer:
    """Renders ``board`` through a camera at given poses; the camera's rays are unprojected once."""

    def __init__(self, lens: RayCamera, board: Board) -> None:
        self.lens, self.board = lens, board
        self.texture = board.image(TEXTURE_PX).astype(np.float32)
        rays, self.valid = lens.unproject(pixel_grid(lens.width, lens.height))
        self.rays = rays.reshape(lens.height, lens.width, 3)

    def render(
        self, rotation: F64, translation: F64, *, rng: np.random.Generator, noise: float = 2.0
    ) -> BoardView:
        normal = rotation[:, 2]
        along = self.rays @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = (normal @ translation) / along
        hit = self.valid.reshape(along.shape) & (depth > 0)
        points = self.rays * depth[..., None] - translation
        board_xy = points @ rotation[:, :2]  # in the board's frame, metres
        scale = TEXTURE_PX / self.board.square_m
        map_x = np.where(hit, (board_xy[..., 0] * scale) + TEXTURE_PX - 0.5, -1).astype(np.float32)
        map_y = np.where(hit, (board_xy[..., 1] * scale) + TEXTURE_PX - 0.5, -1).astype(np.float32)
        picture = cv2.remap(
            self.texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=90
        )
        picture = np.asarray(cv2.GaussianBlur(picture, (0, 0), 0.7), np.float32)
        picture += rng.normal(0, noise, picture.shape).astype(np.float32)
        return BoardView(np.clip(picture, 0, 255).astype(np.uint8), rotation, translation)


def render_views(
    lens: KannalaBrandt | Pinhole, board: Board, count: int, *, seed: int = 0, noise: float = 2.0
) -> list[BoardView]:
    """``count`` views of ``board`` through ``lens``: over a fisheye's whole field, or a pinhole's image."""
    rng = np.random.default_rng(seed)
    renderer = Renderer(lens, board)
    if isinstance(lens, Pinhole):
        poses = pinhole_poses(lens, board, count, rng)
    else:
        poses = random_poses(lens, board, count, rng)
    return [renderer.render(r, t, rng=rng, noise=noise) for r, t in poses]
