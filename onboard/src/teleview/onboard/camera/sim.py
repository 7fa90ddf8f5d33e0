"""The simulated camera driver: renders the simulated rig (``teleview.sim.render``) at the camera's rate,
from the live gimbal, zoom and body state."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from teleview.common.devices import SimCamera
from teleview.common.geometry import Quat, quat_to_matrix
from teleview.common.images import Image
from teleview.common.rig import RigConfig
from teleview.onboard.camera.base import Camera, CameraError, CapturedFrame
from teleview.sim.render import render_omni_fast, render_ptz_fast
from teleview.sim.world import World

F64 = NDArray[np.float64]
#: The omni is rendered again once the vehicle has moved this far (m) since its last render (3008 px
#: across 360°: 2 cm at 6 m is 1.6 of its pixels), not at every frame: a render takes a sixth of a second.
OMNI_MOVE_M = 0.02


@dataclass(frozen=True)
class SimSources:
    """What the simulated cameras see: the world (or one still being made), the rig, and the live gimbal,
    zoom and body state."""

    world: World | Future[World]
    rig: RigConfig
    gimbal: Callable[[], Quat]
    zoom_mm: Callable[[], float]
    body: Callable[[], Quat]
    #: Where the vehicle is (world, m): the cameras render from there.
    centre: Callable[[], F64] = lambda: np.zeros(3)


class SimCameraDriver(Camera):
    """Renders the simulated rig at ``fps``.

    Capture time: the instant the gimbal (PTZ) or body (omni) attitude is sampled for the render, which
    is what an exposure at that instant would show. Each image is rendered again only when what it
    depends on changed (the PTZ's attitude and zoom, the body's attitude); otherwise the driver hands over
    the same image object, whose JPEG the stream reuses. Every frame is still published as a new frame.
    """

    def __init__(self, name: str, config: SimCamera, sources: SimSources) -> None:
        super().__init__(name)
        if name not in ("ptz", "omni"):
            raise CameraError(f"sim camera {name!r}: the simulated rig has a 'ptz' and an 'omni' camera")
        self.config = config
        self.sources = sources
        self._stop = threading.Event()
        self._wake = threading.Event()  # the world is ready, or a stop
        self._next = 0.0
        self._omni_cache: tuple[bytes, Image, F64] | None = None
        self._ptz_cache: tuple[bytes, Image] | None = None
        if isinstance(sources.world, Future):
            sources.world.add_done_callback(lambda _world: self._wake.set())

    def connect(self) -> None:
        self._stop.clear()
        self._wake.clear()
        if not isinstance(self.sources.world, Future) or self.sources.world.done():
            self._wake.set()
        self._next = time.monotonic()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def _world(self) -> World | None:
        """The world to render; waits for one still being made (None if stopped meanwhile)."""
        source = self.sources.world
        if isinstance(source, World):
            return source
        self._wake.wait()
        if self._stop.is_set():
            return None
        try:
            return source.result()
        except Exception as exc:  # whatever stopped the world being made: this camera cannot work
            raise CameraError(f"sim camera {self.name}: no simulated world ({exc})") from exc

    def read(self) -> CapturedFrame | None:
        world = self._world()
        if world is None:
            return None
        period = 1.0 / self.config.fps
        self._next = max(self._next + period, time.monotonic())
        if self._stop.wait(max(0.0, self._next - time.monotonic())):  # paced by the frame clock
            return None
        if self.name == "ptz":
            q = self.sources.gimbal()
            focal = self.sources.zoom_mm()
            centre = self.sources.centre()
            capture_ns = time.time_ns()
            # 1e-9: 1e-5 px at any zoom. The centre matters only with a plane in the scene.
            moved = centre if world.plane is not None else np.zeros(3)
            ptz_key = np.round(np.concatenate([q, [focal], moved]), 9).tobytes()
            if self._ptz_cache is None or self._ptz_cache[0] != ptz_key:
                image = render_ptz_fast(world, self.sources.rig.ptz.model(), q, focal, centre=moved)
                self._ptz_cache = (ptz_key, image)
            image = self._ptz_cache[1]
            truth = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            return CapturedFrame(
                capture_ns, image.shape[1], image.shape[0], image=image, focal_mm=focal, sim_q=truth
            )
        q_wb = self.sources.body()
        centre = self.sources.centre() if world.plane is not None else np.zeros(3)
        capture_ns = time.time_ns()
        key = np.round(q_wb, 9).tobytes()
        cached = self._omni_cache
        if cached is None or cached[0] != key or float(np.linalg.norm(centre - cached[2])) > OMNI_MOVE_M:
            rig = self.sources.rig.omni
            r_wb = quat_to_matrix(q_wb)
            image = render_omni_fast(world, rig.camera(), r_wb @ rig.r_bo(), centre + r_wb @ rig.t_bo())
            cached = self._omni_cache = (key, image, centre)
        image = cached[1]
        return CapturedFrame(capture_ns, image.shape[1], image.shape[0], image=image)

    def disconnect(self) -> None:
        self.stop()
