"""The simulated cameras: exact renderers of the PTZ view and the (dual-)fisheye omni image, and the driver.

Plain functions, usable offline (the evaluation and tests) and by the simulated camera driver. Each
pixel's ray is cast into :class:`~teleview.onboard.camera.sim_world.World`; rays in the camera frame are
cached per camera model and size, so a render costs one rotation and one texture lookup.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import DualFisheye, KannalaBrandt, ZoomPinhole, pinhole_rays, pixel_grid
from teleview.common.devices import SimCamera
from teleview.common.geometry import Mat3, Quat, optical_rotation, quat_to_matrix
from teleview.common.grid import cell_pixels, grid_points, upsample
from teleview.common.images import Image, as_image
from teleview.common.rig import RigConfig
from teleview.onboard.camera.base import Camera, CameraError, CapturedFrame
from teleview.onboard.camera.sim_world import World, panorama_coords

F64 = NDArray[np.float64]


@functools.lru_cache(maxsize=16)
def _pinhole_rays(k_bytes: bytes, width: int, height: int) -> F64:
    k = np.frombuffer(k_bytes, dtype=np.float64).reshape(3, 3)
    return pinhole_rays(k, pixel_grid(width, height))


@functools.lru_cache(maxsize=4)
def _omni_rays(model: DualFisheye | KannalaBrandt) -> tuple[F64, NDArray[np.bool_]]:
    pixels = pixel_grid(model.width, model.height)
    return model.unproject(pixels)


def render_ptz(
    world: World,
    camera: ZoomPinhole,
    q_wg: Quat,
    focal_mm: float,
    *,
    size: tuple[int, int] | None = None,
    centre: F64 | None = None,
) -> Image:
    """The PTZ image at gimbal attitude ``q_wg`` and zoom ``focal_mm``, at ``size`` (default native)."""
    width, height = size or (camera.width, camera.height)
    k = camera.intrinsics(focal_mm, (width, height))
    rays = _pinhole_rays(k.tobytes(), width, height) @ optical_rotation(q_wg).T
    c = np.zeros(3) if centre is None else centre
    return world.sample(c, rays, px_per_rad=float(k[0, 0]))


def render_ptz_fast(
    world: World,
    camera: ZoomPinhole,
    q_wg: Quat,
    focal_mm: float,
    *,
    size: tuple[int, int] | None = None,
    step: int = 16,
) -> Image:
    """:func:`render_ptz` for live use: texture coordinates on a coarse grid, upsampled, one remap.

    Cells that straddle the panorama's seam or come near a pole are mapped pixel by pixel. Worlds with an
    inspection plane take the exact path.
    """
    if world.plane is not None:
        return render_ptz(world, camera, q_wg, focal_mm, size=size)
    width, height = size or (camera.width, camera.height)
    k = camera.intrinsics(focal_mm, (width, height))
    r = optical_rotation(q_wg)
    pano = world.level(float(k[0, 0]))
    ph, pw = pano.shape[:2]
    grid = grid_points(width, height, step)
    map_x, map_y = panorama_coords(pinhole_rays(k, grid) @ r.T, pw, ph)
    # Longitude relative to the view's centre, so the map is continuous across the panorama's seam;
    # the remap wraps coordinates beyond the texture's width.
    centre = map_x[map_x.shape[0] // 2, map_x.shape[1] // 2]
    map_x = centre + (map_x - centre + pw / 2) % pw - pw / 2
    corners = np.stack([map_x[:-1, :-1], map_x[:-1, 1:], map_x[1:, :-1], map_x[1:, 1:]])
    near_pole = (map_y < ph * 0.03) | (map_y > ph * 0.97)
    pole_cells = near_pole[:-1, :-1] | near_pole[:-1, 1:] | near_pole[1:, :-1] | near_pole[1:, 1:]
    bad = (corners.max(axis=0) - corners.min(axis=0) > pw / 16) | pole_cells
    full_x = upsample(map_x, width, height)
    full_y = upsample(map_y, width, height)
    if bad.any():
        pixels = cell_pixels(bad, width, height)
        ex, ey = panorama_coords(pinhole_rays(k, pixels) @ r.T, pw, ph)
        rows, cols = pixels[:, 1].astype(np.intp), pixels[:, 0].astype(np.intp)
        full_x[rows, cols] = ex
        full_y[rows, cols] = ey
    return as_image(cv2.remap(pano, full_x, full_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP))


def render_omni(world: World, model: DualFisheye | KannalaBrandt, r_wo: Mat3, centre: F64) -> Image:
    """The omni image of a camera with optical frame ``r_wo`` at ``centre``; black outside the lens."""
    rays_o, valid = _omni_rays(model)
    fx = model.front.fx if isinstance(model, DualFisheye) else model.fx
    img = world.sample(centre, rays_o @ r_wo.T, px_per_rad=fx)
    img[~valid] = 0
    return img


@dataclass(frozen=True)
class SimSources:
    """What the simulated cameras see: the world, the rig, and the live gimbal, zoom and body state."""

    world: World
    rig: RigConfig
    gimbal: Callable[[], Quat]
    zoom_mm: Callable[[], float]
    body: Callable[[], Quat]


class SimCameraDriver(Camera):
    """Renders the simulated rig at ``fps``.

    Capture time: the instant the gimbal (PTZ) or body (omni) attitude is sampled for the render, which
    is what an exposure at that instant would show. The omni image is rendered again only when the body
    moves; every frame is still encoded and published as a new frame.
    """

    def __init__(self, name: str, config: SimCamera, sources: SimSources) -> None:
        super().__init__(name)
        if name not in ("ptz", "omni"):
            raise CameraError(f"sim camera {name!r}: the simulated rig has a 'ptz' and an 'omni' camera")
        self.config = config
        self.sources = sources
        self._stop = threading.Event()
        self._next = 0.0
        self._omni_cache: tuple[bytes, Image] | None = None

    def connect(self) -> None:
        self._stop.clear()
        self._next = time.monotonic()

    def stop(self) -> None:
        self._stop.set()

    def read(self) -> CapturedFrame | None:
        period = 1.0 / self.config.fps
        self._next = max(self._next + period, time.monotonic())
        if self._stop.wait(max(0.0, self._next - time.monotonic())):  # paced by the frame clock
            return None
        if self.name == "ptz":
            q = self.sources.gimbal()
            focal = self.sources.zoom_mm()
            capture_ns = time.time_ns()
            image = render_ptz_fast(self.sources.world, self.sources.rig.ptz.model(), q, focal)
            return CapturedFrame(capture_ns, image.shape[1], image.shape[0], image=image, focal_mm=focal)
        q_wb = self.sources.body()
        capture_ns = time.time_ns()
        key = np.round(q_wb, 9).tobytes()
        if self._omni_cache is None or self._omni_cache[0] != key:
            rig = self.sources.rig.omni
            r_wb = quat_to_matrix(q_wb)
            image = render_omni(self.sources.world, rig.camera(), r_wb @ rig.r_bo(), r_wb @ rig.t_bo())
            self._omni_cache = (key, image)
        image = self._omni_cache[1]
        return CapturedFrame(capture_ns, image.shape[1], image.shape[0], image=image)

    def disconnect(self) -> None:
        self._stop.set()
