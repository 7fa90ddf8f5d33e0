"""The simulated world: a textured panorama sphere at infinity, optionally an inspection plane in front.

The texture is any image file or a built-in deterministic procedural one that looks like the underside
of a steel bridge: girders, stiffeners, bracing, gusset plates with bolts, rust, a crack and some text.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.images import Image, as_image
from teleview.sim.disk_cache import cached_image

F64 = NDArray[np.float64]
log = logging.getLogger("teleview.sim.world")

#: The generator's version, part of the texture cache's key; raise it when the picture it makes changes.
#: (The key also holds a digest of the generator's source code, so an edit invalidates the cache anyway.)
TEXTURE_VERSION = 1
#: The built-in world: an 8192x4096 texture from seed 7.
DEFAULT_TEXTURE = (8192, 4096, 7)
#: Reports the texture's progress: the fraction done and the stage that comes next.
Progress = Callable[[float, str], None]


def _smooth_noise(rng: np.random.Generator, width: int, height: int, cells: int) -> NDArray[np.float32]:
    """Value noise in [-1, 1]: random values on a coarse grid, upsampled with cubic interpolation."""
    coarse = rng.uniform(-1.0, 1.0, (max(2, cells * height // width), cells)).astype(np.float32)
    return np.asarray(cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC))


def _draw_gusset(img: Image, rng: np.random.Generator, cx: int, cy: int, size: int) -> None:
    pts = np.array(
        [
            (cx - size, cy - size // 2),
            (cx - size // 2, cy - size),
            (cx + size, cy - size // 3),
            (cx + size // 2, cy + size),
            (cx - size // 3, cy + size // 2),
        ],
        np.int32,
    )
    shade = int(rng.integers(95, 130))
    cv2.fillPoly(img, [pts], (shade + 10, shade + 5, shade - 5), lineType=cv2.LINE_AA)
    cv2.polylines(img, [pts], True, (40, 40, 45), max(1, size // 40), cv2.LINE_AA)
    step = max(6, size // 5)
    radius = max(2, size // 22)
    for by in range(cy - size // 2, cy + size // 2, step):
        for bx in range(cx - size // 2, cx + size // 2, step):
            if cv2.pointPolygonTest(pts, (float(bx), float(by)), False) > 0:
                cv2.circle(img, (bx, by), radius, (55, 55, 60), -1, cv2.LINE_AA)
                cv2.circle(
                    img, (bx - radius // 3, by - radius // 3), max(1, radius // 3), (190, 190, 195), -1
                )


def procedural_texture(width: int = 8192, height: int = 4096, seed: int = 7) -> Image:
    """A deterministic steel-bridge texture (BGR), rich in detail at every scale (made, not cached)."""
    return _procedural_texture(width, height, seed).copy()


@functools.lru_cache(maxsize=4)
def _procedural_texture(width: int, height: int, seed: int) -> Image:
    return build_texture(width, height, seed)


def build_texture(width: int, height: int, seed: int, *, progress: Progress | None = None) -> Image:
    """Make the steel-bridge texture; ``progress`` hears of each stage. Read-only."""
    report = progress or (lambda _done, _stage: None)
    report(0.0, "noise")
    rng = np.random.default_rng(seed)
    img = _base(rng, width, height)
    unit = max(8, width // 64)
    report(0.45, "girders and stiffeners")
    _girders(img, unit)
    report(0.47, "bolts and bracing")
    _bolts_and_bracing(img, rng, unit)
    report(0.48, "rust")
    img = _rust(img, rng, unit)
    _crack(img, rng)
    report(0.97, "marks and labels")
    _marks(img, rng, unit)
    img.setflags(write=False)
    report(1.0, "done")
    return img


def _base(rng: np.random.Generator, width: int, height: int) -> Image:
    """Steel: noise at three scales and grain, very slightly warm."""
    base = 128 + 30 * _smooth_noise(rng, width, height, 24) + 14 * _smooth_noise(rng, width, height, 160)
    base += 10 * _smooth_noise(rng, width, height, 1024)  # pitting, fine enough to tell a sharp view
    base += rng.standard_normal((height, width), dtype=np.float32) * np.float32(7.0)
    grey = np.asarray(cv2.convertScaleAbs(base))
    return as_image(
        cv2.merge([cv2.convertScaleAbs(grey, alpha=0.97), grey, cv2.convertScaleAbs(grey, alpha=1.02)])
    )


def _girders(img: Image, unit: int) -> None:
    """Girders: horizontal bands with flanges; stiffeners: vertical members every few units."""
    height, width = img.shape[:2]
    for gy in range(unit * 2, height - unit, unit * 5):
        h = unit
        cv2.rectangle(img, (0, gy), (width, gy + h), (92, 84, 78), -1)
        cv2.rectangle(img, (0, gy - h // 6), (width, gy), (70, 64, 60), -1)
        cv2.rectangle(img, (0, gy + h), (width, gy + h + h // 6), (70, 64, 60), -1)
    for sx in range(unit, width, unit * 3):
        w = max(3, unit // 3)
        cv2.rectangle(img, (sx, 0), (sx + w, height), (100, 96, 90), -1)
        cv2.line(img, (sx, 0), (sx, height), (50, 48, 46), max(1, w // 6))
        for wy in range(0, height, max(4, unit // 8)):  # weld beads along the stiffener's edge
            cv2.ellipse(
                img, (sx + w, wy), (max(1, unit // 40), max(2, unit // 20)), 0, 0, 360, (120, 116, 112), -1
            )


def _bolts_and_bracing(img: Image, rng: np.random.Generator, unit: int) -> None:
    height, width = img.shape[:2]
    # Bolt rows along every flange.
    pitch, radius = max(4, unit // 5), max(1, unit // 24)
    for gy in range(unit * 2, height - unit, unit * 5):
        for by in (gy - unit // 12, gy + unit + unit // 12):
            for bx in range(pitch // 2, width, pitch):
                cv2.circle(img, (bx, by), radius, (45, 45, 50), -1, cv2.LINE_AA)
    # Bracing: diagonals between stiffeners.
    for i, sx in enumerate(range(unit, width - unit * 3, unit * 6)):
        y0 = unit * 2 + (i % 3) * unit * 5
        y1 = min(height - 1, y0 + unit * 5)
        cv2.line(img, (sx, y0), (sx + unit * 6, y1), (84, 80, 76), max(2, unit // 5), cv2.LINE_AA)
        cv2.line(img, (sx, y1), (sx + unit * 6, y0), (84, 80, 76), max(2, unit // 5), cv2.LINE_AA)
    # Gusset plates with bolts at some joints.
    for _ in range(48):
        cx = int(rng.integers(unit, width - unit))
        cy = int(rng.integers(unit, height - unit))
        _draw_gusset(img, rng, cx, cy, int(rng.integers(unit // 2, unit + unit // 2)))


def _rust(img: Image, rng: np.random.Generator, unit: int) -> Image:
    """Rust stains, drawn and blurred at an eighth of the resolution."""
    height, width = img.shape[:2]
    small = (max(8, width // 8), max(8, height // 8))
    rust = np.zeros((small[1], small[0]), np.float32)
    for _ in range(60):
        c = (int(rng.integers(0, small[0])), int(rng.integers(0, small[1])))
        axes = (
            int(rng.integers(unit // 32 + 1, unit // 4 + 2)),
            int(rng.integers(unit // 32 + 1, unit // 8 + 2)),
        )
        cv2.ellipse(rust, c, axes, float(rng.uniform(0, 180)), 0, 360, float(rng.uniform(0.3, 0.8)), -1)
    rust = np.asarray(
        cv2.resize(cv2.GaussianBlur(rust, (0, 0), max(1.0, unit / 32)), (width, height)), np.float32
    )
    colour = np.full_like(img, (40, 80, 150))
    return as_image(cv2.blendLinear(img, colour, np.float32(1.0) - rust, rust))


def _crack(img: Image, rng: np.random.Generator) -> None:
    """A crack: a jagged random walk across a girder."""
    height, width = img.shape[:2]
    pts = [(width // 3, height // 2)]
    for _ in range(200):
        x, y = pts[-1]
        pts.append((x + int(rng.integers(2, 9)), y + int(rng.integers(-6, 7))))
    cv2.polylines(img, [np.array(pts, np.int32)], False, (20, 20, 25), 2, cv2.LINE_AA)


def _marks(img: Image, rng: np.random.Generator, unit: int) -> None:
    """Small stencils (member marks readable only in a sharp view), and text at several sizes."""
    height, width = img.shape[:2]
    for _ in range(600):
        mark = f"{chr(65 + int(rng.integers(0, 26)))}-{int(rng.integers(1, 99))}"
        org = (int(rng.integers(0, width - unit)), int(rng.integers(unit // 2, height)))
        ink = (235, 235, 240) if rng.uniform() < 0.5 else (20, 20, 25)
        size = float(rng.uniform(0.5, 1.0)) * width / 8192
        cv2.putText(img, mark, org, cv2.FONT_HERSHEY_PLAIN, size, ink, 1, cv2.LINE_AA)
    labels = ["PIER 7", "G-12", "SPAN 3 N", "INSPECT 2026-05", "BOLT ROW C", "WELD 44", "teleview"]
    for _ in range(40):
        label = labels[int(rng.integers(0, len(labels)))]
        scale = float(rng.uniform(0.6, 4.0)) * width / 8192
        org = (int(rng.integers(0, width - unit * 4)), int(rng.integers(unit, height - unit)))
        ink = (230, 230, 235) if rng.uniform() < 0.5 else (25, 25, 30)
        cv2.putText(img, label, org, cv2.FONT_HERSHEY_SIMPLEX, max(scale, 0.4), ink, 2, cv2.LINE_AA)


#: Every function the texture is made by: their code is part of its cache key.
_MAKERS = (
    _smooth_noise,
    _draw_gusset,
    build_texture,
    _base,
    _girders,
    _bolts_and_bracing,
    _rust,
    _crack,
    _marks,
)


def texture_key(width: int, height: int, seed: int) -> dict[str, str | int | float]:
    """What the texture depends on: its parameters, the generator's version and code, OpenCV and NumPy."""
    code = "".join(inspect.getsource(f) for f in _MAKERS)
    return {
        "width": width,
        "height": height,
        "seed": seed,
        "generator": TEXTURE_VERSION,
        "code": hashlib.sha256(code.encode()).hexdigest()[:16],
        "opencv": cv2.__version__,
        "numpy": np.__version__,
    }


def cached_texture(
    width: int, height: int, seed: int, *, directory: Path | None = None, progress: Progress | None = None
) -> Image:
    """The procedural texture from the disk cache (:mod:`~teleview.sim.disk_cache`), made and
    cached there on the first run. Read-only."""
    image = cached_image(
        f"bridge-{width}x{height}-seed{seed}",
        texture_key(width, height, seed),
        lambda: build_texture(width, height, seed, progress=progress),
        directory=directory,
        what=f"world texture {width}x{height}",
    )
    image.setflags(write=False)
    return image


def load_texture(path: str | Path) -> Image:
    """A texture from any image file OpenCV reads (BGR)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"cannot read texture image {str(path)!r} (missing, or not an image OpenCV reads)")
    return as_image(img)


@dataclass(frozen=True)
class Plane:
    """An inspection plane ``n . X = distance`` in the world, textured with ``metres_per_px``."""

    normal: tuple[float, float, float] = (1.0, 0.0, 0.0)
    distance_m: float = 10.0
    metres_per_px: float = 0.004

    def __post_init__(self) -> None:
        if not (math.isfinite(self.distance_m) and self.distance_m > 0):
            raise ValueError(f"plane distance must be a positive number of metres, got {self.distance_m}")
        if not np.isclose(np.linalg.norm(self.normal), 1.0, atol=1e-6):
            raise ValueError(f"plane normal must be a unit vector, got {self.normal}")

    def axes(self) -> tuple[F64, F64]:
        """Two in-plane unit axes (texture x and y)."""
        n = np.asarray(self.normal, dtype=np.float64)
        down = np.array([0.0, 0.0, 1.0])
        e1 = np.cross(down, n)
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.array([0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        return e1, np.cross(n, e1)


def panorama_coords(rays: F64, width: int, height: int) -> tuple[F64, F64]:
    """Equirectangular pixel coordinates of world ``rays``: longitude east of north across, up at the top."""
    x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
    lon = np.arctan2(y, x)
    lat = np.arctan2(-z, np.hypot(x, y))
    return (lon + math.pi) / (2 * math.pi) * width - 0.5, (math.pi / 2 - lat) / math.pi * height - 0.5


@dataclass(frozen=True)
class World:
    """A panorama sphere at infinity (equirectangular texture) and, optionally, a plane in front of it."""

    panorama: Image
    plane: Plane | None = None
    plane_texture: Image | None = None
    _pyramid: list[Image] = field(default_factory=list, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.panorama.ndim != 3 or self.panorama.shape[2] != 3 or self.panorama.dtype != np.uint8:
            raise ValueError(
                f"panorama must be an HxWx3 uint8 image, got {self.panorama.shape} {self.panorama.dtype}"
            )
        levels = [self.panorama]
        while levels[-1].shape[1] > 1024:
            levels.append(as_image(cv2.pyrDown(levels[-1])))
        self._pyramid.extend(levels)

    def level(self, px_per_rad: float) -> Image:
        """The pyramid level whose resolution is the lowest that still matches the camera's."""
        for level in reversed(self._pyramid):
            if level.shape[1] / (2 * math.pi) >= px_per_rad:
                return level
        return self._pyramid[0]

    def sample(self, centre: F64, rays: F64, *, px_per_rad: float) -> Image:
        """Colours along world ``rays`` (H, W, 3) from ``centre``: the plane if hit, else the panorama."""
        pano = self.level(px_per_rad)
        ph, pw = pano.shape[:2]
        map_x, map_y = (m.astype(np.float32) for m in panorama_coords(rays, pw, ph))
        out = as_image(cv2.remap(pano, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP))
        if self.plane is None:
            return out
        tex, tx, ty, on_plane = self.plane_coords(centre, rays, pw)
        plane_img = as_image(
            cv2.remap(
                tex,
                tx.astype(np.float32),
                ty.astype(np.float32),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REFLECT,
            )
        )
        out[on_plane] = plane_img[on_plane]
        return out

    def plane_source(self, pw: int) -> tuple[Image, float]:
        """The plane's texture for a camera that samples the panorama's level ``pw`` wide, and its metres
        per texture pixel: its own texture, or that level of the panorama (keeping the plane's size)."""
        assert self.plane is not None
        if self.plane_texture is not None:
            return self.plane_texture, self.plane.metres_per_px
        level = next(p for p in self._pyramid if p.shape[1] == pw)
        return level, self.plane.metres_per_px * self.panorama.shape[1] / pw

    def plane_coords(self, centre: F64, rays: F64, pw: int) -> tuple[Image, F64, F64, NDArray[np.bool_]]:
        """Where world ``rays`` from ``centre`` meet the plane in its texture (:meth:`plane_source`): the
        texture, its x and y there, and whether each ray meets the textured part of the plane."""
        assert self.plane is not None
        tex, mpp = self.plane_source(pw)
        n = np.asarray(self.plane.normal, dtype=np.float64)
        denom = rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (self.plane.distance_m - float(n @ centre)) / denom
        hit = np.isfinite(s) & (s > 0)
        points = centre + rays * np.where(hit, s, 0.0)[..., None]
        e1, e2 = self.plane.axes()
        th, tw = tex.shape[:2]
        tx = points @ e1 / mpp + tw / 2 - 0.5
        ty = points @ e2 / mpp + th / 2 - 0.5
        on_plane = hit & (tx >= 0) & (tx <= tw - 1) & (ty >= 0) & (ty <= th - 1)
        return tex, tx, ty, on_plane


def _log_progress(done: float, stage: str) -> None:
    log.info("world texture: %.0f %% made%s", done * 100, "" if done >= 1 else f", next: {stage}")


@functools.lru_cache(maxsize=1)
def default_texture() -> Image:
    """The built-in bridge panorama (made once, then read from the disk cache)."""
    return cached_texture(*DEFAULT_TEXTURE, progress=_log_progress)


def default_world(*, texture: Image | None = None, plane_distance_m: float | None = None) -> World:
    """The built-in scene (or ``texture`` as the world), with an inspection plane if a distance is given."""
    pano = texture if texture is not None else default_texture()
    plane = Plane(distance_m=plane_distance_m) if plane_distance_m is not None else None
    return World(panorama=pano, plane=plane)


def world_in_background(build: Callable[[], World] = default_world) -> Future[World]:
    """``build()`` on a thread of its own, so a service starts at once and its cameras wait for the world.

    A cold cache takes seconds (the log shows the progress); a failure is logged and becomes the future's.
    """
    future: Future[World] = Future()

    def run() -> None:
        started = time.monotonic()
        future.set_running_or_notify_cancel()
        try:
            world = build()
        except Exception as exc:
            log.exception("simulated world: cannot be made")
            future.set_exception(exc)
            return
        log.info("simulated world: ready after %.2f s", time.monotonic() - started)
        future.set_result(world)

    threading.Thread(target=run, name="sim-world", daemon=True).start()
    return future
