"""The simulated cameras' renderers: the PTZ view and the (dual-)fisheye omni image.

Plain functions, usable offline (the evaluation, benchmarks and tests) and by the onboard service's
simulated camera driver (``teleview.onboard.camera.sim``). Each
pixel's ray is cast into :class:`~teleview.sim.world.World`; rays in the camera frame are
cached per camera model and size, so a render costs one rotation and one texture lookup.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from teleview.common.cameras import (
    DualFisheye,
    KannalaBrandt,
    ZoomPinhole,
    pinhole_rays,
    pixel_grid,
)
from teleview.common.geometry import Mat3, Quat, optical_rotation
from teleview.common.grid import cell_pixels, grid_points, upsample
from teleview.common.images import Image, as_image
from teleview.sim.render_plane import ptz_on_plane
from teleview.sim.world import World, panorama_coords

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]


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


_buffers = threading.local()

#: Output rows per strip of a fast PTZ render: its maps (float and fixed-point, 0.9 MB at 1920 wide) stay
#: in the L2 cache from their upsampling to the remap; and at up to 2048 wide a strip is under OpenCV's
#: 64 K pixel grain, so each call runs on the calling thread: no handoff to a pool thread that a busy
#: core holds back (on this shared 2-core machine, 68-row strips took 2.0x a warp, 32-row ones 1.6x).
STRIP_ROWS = 32


@dataclass(frozen=True)
class _StripMaps:
    """One thread's maps for one strip: float coordinates, then OpenCV's fixed-point pair."""

    x: NDArray[np.float32]
    y: NDArray[np.float32]
    xy: NDArray[np.int16]  # (rows, width, 2) integer texel
    frac: NDArray[np.uint16]  # (rows, width) interpolation table index


def _strip_maps(width: int) -> _StripMaps:
    """This thread's strip maps for ``width``, made once: fresh pages at every frame cost as much as the
    work (a live camera renders one size from one thread)."""
    cache: dict[int, _StripMaps] = _buffers.__dict__.setdefault("strips", {})
    if width not in cache:
        cache.clear()
        rows = STRIP_ROWS
        cache[width] = _StripMaps(
            np.empty((rows, width), np.float32),
            np.empty((rows, width), np.float32),
            np.empty((rows, width, 2), np.int16),
            np.empty((rows, width), np.uint16),
        )
    return cache[width]


def _panorama_coords32(rays: NDArray[np.float32], width: int, height: int) -> tuple[F32, F32]:
    """:func:`panorama_coords` of (N, 3) ``rays`` in float32: several times quicker than in float64; off
    by under 0.1 texel of longitude near a pole, where texels are narrow, and under 0.001 elsewhere."""
    x, y, z = rays[:, 0], rays[:, 1], rays[:, 2]
    lon = np.arctan2(y, x)
    lat = np.arctan2(-z, np.hypot(x, y))
    map_x = (lon + np.float32(math.pi)) * np.float32(width / (2 * math.pi)) - np.float32(0.5)
    map_y = (np.float32(math.pi / 2) - lat) * np.float32(height / math.pi) - np.float32(0.5)
    return map_x, map_y


def _pinhole_panorama_coords(m: Mat3, pixels: F64, width: int, height: int) -> tuple[F32, F32]:
    """:func:`panorama_coords` of the rays ``m @ (x, y, 1)`` through ``pixels``, with OpenCV's
    per-element transform in float32: ten times quicker than float64 products (:func:`_panorama_coords32`)."""
    uv1 = np.ones((len(pixels), 1, 3), np.float32)
    uv1[:, 0, :2] = pixels
    return _panorama_coords32(np.asarray(cv2.transform(uv1, m), np.float32)[:, 0], width, height)


def _exact_pixels(
    map_x: F64, map_y: F64, m: Mat3, size: tuple[int, int], pano_size: tuple[int, int]
) -> tuple[NDArray[np.intp], NDArray[np.intp], F32, F32]:
    """The output pixels of the grid cells that straddle the panorama's seam or come near a pole, in row
    order (so each strip's are one slice), and their exact texture coordinates."""
    (width, height), (pw, ph) = size, pano_size
    corners = np.stack([map_x[:-1, :-1], map_x[:-1, 1:], map_x[1:, :-1], map_x[1:, 1:]])
    near_pole = (map_y < ph * 0.03) | (map_y > ph * 0.97)
    pole_cells = near_pole[:-1, :-1] | near_pole[:-1, 1:] | near_pole[1:, :-1] | near_pole[1:, 1:]
    bad = (corners.max(axis=0) - corners.min(axis=0) > pw / 16) | pole_cells
    if not bad.any():
        empty = np.zeros(0, np.intp)
        return empty, empty, np.zeros(0, np.float32), np.zeros(0, np.float32)
    pixels = cell_pixels(bad, width, height)
    ex, ey = _pinhole_panorama_coords(m, pixels, pw, ph)
    return pixels[:, 1].astype(np.intp), pixels[:, 0].astype(np.intp), ex, ey


def _ptz_with_plane(
    world: World,
    camera: ZoomPinhole,
    q_wg: Quat,
    focal_mm: float,
    *,
    size: tuple[int, int] | None,
    centre: F64 | None,
) -> Image:
    """A PTZ view in a world with a plane: one warp of its texture if the plane fills it, else exact."""
    width, height = size or (camera.width, camera.height)
    c = np.zeros(3) if centre is None else np.asarray(centre, np.float64)
    k = camera.intrinsics(focal_mm, (width, height))
    plane_only = ptz_on_plane(world, k, optical_rotation(q_wg), c, (width, height))
    return (
        render_ptz(world, camera, q_wg, focal_mm, size=size, centre=c) if plane_only is None else plane_only
    )


def render_ptz_fast(
    world: World,
    camera: ZoomPinhole,
    q_wg: Quat,
    focal_mm: float,
    *,
    size: tuple[int, int] | None = None,
    step: int = 16,
    centre: F64 | None = None,
) -> Image:
    """:func:`render_ptz` for live use: texture coordinates on a coarse grid, upsampled, one remap.

    Cells that straddle the panorama's seam or come near a pole are mapped pixel by pixel. The image is
    made in strips of :data:`STRIP_ROWS` rows (upsampled maps, fixed-point maps, remap), so the maps
    never leave the cache. A view of an inspection plane alone (from ``centre``) is one warp of its
    texture (:func:`ptz_on_plane`); one that also sees past the plane takes the exact path.
    """
    if world.plane is not None:
        return _ptz_with_plane(world, camera, q_wg, focal_mm, size=size, centre=centre)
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
    coarse_x, coarse_y = map_x.astype(np.float32), map_y.astype(np.float32)
    rows, cols, ex, ey = _exact_pixels(map_x, map_y, r @ np.linalg.inv(k), (width, height), (pw, ph))
    maps = _strip_maps(width)
    grid_rows = (map_x.shape[0] - 1) / (height - 1)  # grid rows per output row
    starts = list(range(0, height, STRIP_ROWS))
    exact_at = np.searchsorted(rows, [*starts, height]).tolist()  # each strip's slice of exact pixels
    row_lo, row_hi = coarse_x.min(axis=1).tolist(), coarse_x.max(axis=1).tolist()
    out = np.empty((height, width, 3), np.uint8)  # numpy's allocation: huge pages, few faults
    for i, y0 in enumerate(starts):
        y1 = min(height, y0 + STRIP_ROWS)
        n = y1 - y0
        sx, sy = maps.x[:n], maps.y[:n]
        upsample(coarse_x, width, height, (0, y0, width, y1), out=sx)
        upsample(coarse_y, width, height, (0, y0, width, y1), out=sy)
        i0, i1 = exact_at[i], exact_at[i + 1]
        if i1 > i0:
            sx[rows[i0:i1] - y0, cols[i0:i1]] = ex[i0:i1]
            sy[rows[i0:i1] - y0, cols[i0:i1]] = ey[i0:i1]
        cv2.convertMaps(sx, sy, cv2.CV_16SC2, dstmap1=maps.xy[:n], dstmap2=maps.frac[:n])
        j0, j1 = math.floor(y0 * grid_rows), math.ceil((y1 - 1) * grid_rows) + 1
        if min(row_lo[j0:j1]) < 0 or max(row_hi[j0:j1]) >= pw - 1:
            # Texels beyond the panorama's edge, a whole turn round: in range, the remap's quick path
            # takes them (its border path, pixel by pixel, costs several times more).
            xs = maps.xy[:n, :, 0]
            np.subtract(xs, pw, out=xs, where=xs >= pw)
            np.add(xs, pw, out=xs, where=xs < 0)
        cv2.remap(
            pano, maps.xy[:n], maps.frac[:n], cv2.INTER_LINEAR, dst=out[y0:y1], borderMode=cv2.BORDER_WRAP
        )
    return as_image(out)


def render_omni(world: World, model: DualFisheye | KannalaBrandt, r_wo: Mat3, centre: F64) -> Image:
    """The omni image of a camera with optical frame ``r_wo`` at ``centre``; black outside the lens."""
    rays_o, valid = _omni_rays(model)
    fx = model.front.fx if isinstance(model, DualFisheye) else model.fx
    img = world.sample(centre, rays_o @ r_wo.T, px_per_rad=fx)
    img[~valid] = 0
    return img


#: Texture pixels by which the grid's bilinear map may miss the exact one at a cell's centre; cells that
#: miss by more (near a pole, across the panorama's seam) are mapped pixel by pixel.
GRID_TOLERANCE_PX = 0.5


@dataclass(frozen=True)
class _LensTables:
    """What a fast render needs of one lens that does not depend on the attitude; rays in its own frame."""

    grid_rays: F64  # (ny, nx, 3) at the grid points
    centre_rays: F64  # (ny - 1, nx - 1, 3) at the cells' centres
    rim_pixels: F64  # (n, 2) pixels in the field, of the cells its rim crosses
    rim_rays: F64  # (n, 3) their exact rays
    field: NDArray[np.uint8]  # 255 in the field, 0 outside


@dataclass(frozen=True)
class _LensGrid:
    """One lens of an omni camera: its tables and where it sits in the combined image."""

    lens: KannalaBrandt
    to_omni: Mat3  # rays in the lens's optical frame @ to_omni = rays in {o}
    x0: int  # the lens's first column in the combined image
    size: tuple[int, int]  # its columns and the combined image's rows
    tables: _LensTables
    rim_pixels: F64  # the tables' rim pixels in the combined image


def _cells_any(mask: NDArray[np.bool_], nx: int, ny: int) -> NDArray[np.bool_]:
    """Per cell of a ``nx`` x ``ny`` grid (:func:`grid_points`) over ``mask``: whether any pixel is set."""
    height, width = mask.shape
    col = np.minimum((np.arange(width) * (nx - 1) / (width - 1)).astype(np.int64), nx - 2)
    row = np.minimum((np.arange(height) * (ny - 1) / (height - 1)).astype(np.int64), ny - 2)
    starts_x = np.flatnonzero(np.diff(col, prepend=-1))
    starts_y = np.flatnonzero(np.diff(row, prepend=-1))
    per_col = np.maximum.reduceat(mask.view(np.uint8), starts_x, axis=1)
    return np.asarray(np.maximum.reduceat(per_col, starts_y, axis=0) > 0)


@functools.lru_cache(maxsize=4)
def _lens_tables(lens: KannalaBrandt, height: int, step: int) -> _LensTables:
    size = (lens.width, height)
    grid = grid_points(*size, step)
    ny, nx = grid.shape[:2]
    grid_rays, grid_in = lens.unproject(grid)
    centre_rays, _ = lens.unproject((grid[:-1, :-1] + grid[1:, 1:]) / 2)
    # Inside the field rays are smooth in the pixel; at its rim unproject clamps them. The cells with
    # pixels on both sides of the rim, or a corner outside and a pixel inside, are mapped exactly.
    inside = lens.field(*size)
    out = ~grid_in
    some_out = _cells_any(~inside, nx, ny) | out[:-1, :-1] | out[:-1, 1:] | out[1:, :-1] | out[1:, 1:]
    rim_pixels = cell_pixels(some_out & _cells_any(inside, nx, ny), *size)
    rim_pixels = rim_pixels[inside[rim_pixels[:, 1].astype(np.intp), rim_pixels[:, 0].astype(np.intp)]]
    rim_rays, _ = lens.unproject(rim_pixels)
    return _LensTables(grid_rays, centre_rays, rim_pixels, rim_rays, inside.astype(np.uint8) * np.uint8(255))


def _lens_grid(lens: KannalaBrandt, to_omni: Mat3, x0: int, height: int, step: int) -> _LensGrid:
    tables = _lens_tables(lens, height, step)
    rim_pixels = tables.rim_pixels + np.array([x0, 0.0])
    return _LensGrid(lens, to_omni, x0, (lens.width, height), tables, rim_pixels)


@functools.lru_cache(maxsize=4)
def _omni_grid(model: DualFisheye | KannalaBrandt, step: int) -> tuple[list[_LensGrid], NDArray[np.uint8]]:
    """Per lens of ``model``: its grid (:class:`_LensGrid`); and the combined image's field mask."""
    if isinstance(model, KannalaBrandt):
        grid = _lens_grid(model, np.eye(3), 0, model.height, step)
        return [grid], grid.tables.field
    front = _lens_grid(model.front, np.eye(3), 0, model.height, step)
    back = _lens_grid(model.back, model.r_back, model.front.width, model.height, step)
    return [front, back], np.hstack([front.tables.field, back.tables.field])


def _rotate(rays: F64, r: Mat3) -> F64:
    """``rays @ r.T``: OpenCV's per-element transform, many times quicker than a BLAS product of (N, 3)."""
    if rays.size == 0:
        return np.zeros(rays.shape)
    flat = np.ascontiguousarray(rays, dtype=np.float64).reshape(-1, 1, 3)
    return np.asarray(cv2.transform(flat, r), dtype=np.float64).reshape(rays.shape)


def _unwrap(x: F64, about: F64 | float, width: int) -> F64:
    """Panorama columns ``x`` moved by whole turns to within half a turn of ``about``."""
    return np.asarray(about + (x - about + width / 2) % width - width / 2, dtype=np.float64)


def _coarse_map(t: _LensTables, r_wl: Mat3, pw: int, ph: int) -> tuple[F64, F64, NDArray[np.bool_]]:
    """Panorama coordinates at a lens's grid points (``r_wl``: lens to world), and the cells where
    bilinear upsampling is wrong."""
    map_x, map_y = panorama_coords(_rotate(t.grid_rays, r_wl), pw, ph)
    # Longitude relative to the lens's centre, continuous except where it wraps round (BORDER_WRAP).
    map_x = _unwrap(map_x, map_x[map_x.shape[0] // 2, map_x.shape[1] // 2], pw)
    corners_x = np.stack([map_x[:-1, :-1], map_x[:-1, 1:], map_x[1:, :-1], map_x[1:, 1:]])
    corners_y = np.stack([map_y[:-1, :-1], map_y[:-1, 1:], map_y[1:, :-1], map_y[1:, 1:]])
    mid_x, mid_y = panorama_coords(_rotate(t.centre_rays, r_wl), pw, ph)
    # Bilinear interpolation at a cell's centre is the mean of its corners; compare with the exact map.
    miss_x = np.abs(_unwrap(mid_x, corners_x[0], pw) - corners_x.mean(axis=0))
    miss_y = np.abs(mid_y - corners_y.mean(axis=0))
    spread = corners_x.max(axis=0) - corners_x.min(axis=0)
    bad = (spread > pw / 16) | (miss_x > GRID_TOLERANCE_PX) | (miss_y > GRID_TOLERANCE_PX)
    return map_x, map_y, bad


def _onto_plane(
    world: World, t: _LensTables, r_wl: Mat3, centre: F64, *, pw: int, maps: tuple[F64, F64]
) -> NDArray[np.bool_]:
    """The plane's texture coordinates put into a lens's grid ``maps`` where its rays meet the plane (the
    plane's texture is the panorama's level, one remap samples both); the cells to map exactly: those
    the plane's edge crosses, and plane cells whose centre the grid misses by more than the tolerance."""
    _, px, py, on = world.plane_coords(centre, _rotate(t.grid_rays, r_wl), pw)
    map_x, map_y = maps
    map_x[on], map_y[on] = px[on], py[on]
    corners = np.stack([on[:-1, :-1], on[:-1, 1:], on[1:, :-1], on[1:, 1:]])
    all_on, any_on = corners.all(axis=0), corners.any(axis=0)
    _, mx, my, mid_on = world.plane_coords(centre, _rotate(t.centre_rays, r_wl), pw)
    cx = np.stack([px[:-1, :-1], px[:-1, 1:], px[1:, :-1], px[1:, 1:]]).mean(axis=0)
    cy = np.stack([py[:-1, :-1], py[:-1, 1:], py[1:, :-1], py[1:, 1:]]).mean(axis=0)
    with np.errstate(invalid="ignore"):
        miss = (np.abs(mx - cx) > GRID_TOLERANCE_PX) | (np.abs(my - cy) > GRID_TOLERANCE_PX)
    return np.asarray((any_on & ~all_on) | (all_on & (miss | ~mid_on)))


def render_omni_fast(
    world: World, model: DualFisheye | KannalaBrandt, r_wo: Mat3, centre: F64, *, step: int = 8
) -> Image:
    """:func:`render_omni` for live use: texture coordinates on a coarse grid per lens, upsampled, one remap.

    Exact per pixel where the grid would be wrong: in the cells the field's rim crosses (rays are clamped
    there), and in cells whose centre the grid misses by more than :data:`GRID_TOLERANCE_PX` (near a
    pole, across the panorama's seam). The two lenses of a dual fisheye have grids of their own, so no
    cell spans the seam between them. Worlds with an inspection plane take the exact path.
    """
    lenses, field = _omni_grid(model, step)
    pano = world.level(lenses[0].lens.fx)
    ph, pw = pano.shape[:2]
    full_x = np.empty((model.height, model.width), np.float32)
    full_y = np.empty_like(full_x)
    exact_pixels, exact_rays = [], []
    for g in lenses:
        r_wl = r_wo @ g.to_omni.T  # lens frame to world
        map_x, map_y, bad = _coarse_map(g.tables, r_wl, pw, ph)
        if world.plane is not None:
            bad |= _onto_plane(world, g.tables, r_wl, centre, pw=pw, maps=(map_x, map_y))
        columns = slice(g.x0, g.x0 + g.size[0])
        upsample(map_x, *g.size, out=full_x[:, columns])
        upsample(map_y, *g.size, out=full_y[:, columns])
        exact_pixels.append(g.rim_pixels)
        exact_rays.append(_rotate(g.tables.rim_rays, r_wl))
        if bad.any():
            pixels = cell_pixels(bad, *g.size)
            exact_rays.append(_rotate(g.lens.unproject(pixels)[0], r_wl))
            pixels[:, 0] += g.x0
            exact_pixels.append(pixels)
    pixels = np.concatenate(exact_pixels)
    rays = np.concatenate(exact_rays)
    ex, ey = _panorama_coords32(rays.astype(np.float32), pw, ph)
    if world.plane is not None:
        _, px, py, on = world.plane_coords(centre, rays, pw)
        ex[on], ey[on] = px[on], py[on]
    rows, cols = pixels[:, 1].astype(np.intp), pixels[:, 0].astype(np.intp)
    full_x[rows, cols] = ex
    full_y[rows, cols] = ey
    img = cv2.remap(pano, full_x, full_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return as_image(cv2.bitwise_and(img, img, mask=field))
