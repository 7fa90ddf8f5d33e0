"""A quick start of the simulated rig: the world texture cached on disk, the world made in the background
while the cameras wait for it, and the omni camera rendered on a coarse grid like the PTZ."""

from __future__ import annotations

import logging
import math
import threading
import time
from concurrent.futures import Future
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.common.cameras import DualFisheye, insta360_air_lens
from teleview.common.devices import SimCamera
from teleview.common.geometry import IDENTITY_QUAT, optical_rotation, quat_from_euler, quat_to_matrix
from teleview.common.images import Image
from teleview.common.rig import RigConfig
from teleview.onboard.camera.base import CameraError
from teleview.onboard.camera.factory import make_camera
from teleview.onboard.camera.sim import SimSources
from teleview.sim import disk_cache
from teleview.sim import world as sim_world
from teleview.sim.render import render_omni, render_omni_fast, render_ptz, render_ptz_fast
from teleview.sim.render_plane import ptz_on_plane
from teleview.sim.world import Plane, World, cached_texture, texture_key

SMALL = (256, 128, 3)  # width, height, seed: a texture made in a few milliseconds


def flip_middle_byte(data: bytes) -> bytes:
    middle = len(data) // 2
    return data[:middle] + bytes([data[middle] ^ 0xFF]) + data[middle + 1 :]


@pytest.fixture
def builds(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int, int]]:
    """Every time the generator actually runs (rather than the cache answering)."""
    made: list[tuple[int, int, int]] = []
    real = sim_world.build_texture

    def counting(width: int, height: int, seed: int, **kwargs: object) -> Image:
        made.append((width, height, seed))
        return real(width, height, seed, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(sim_world, "build_texture", counting)
    return made


def test_texture_is_made_once_then_read_from_the_cache(tmp_path: Path, builds: list[object]) -> None:
    first = cached_texture(*SMALL, directory=tmp_path)
    path = disk_cache.cache_path("bridge-256x128-seed3", texture_key(*SMALL), tmp_path)
    assert path.is_file() and len(builds) == 1
    again = cached_texture(*SMALL, directory=tmp_path)
    assert len(builds) == 1, "read back, not made again"
    assert np.array_equal(first, again) and np.array_equal(first, sim_world.procedural_texture(*SMALL))
    assert not again.flags.writeable
    assert [p.name for p in tmp_path.iterdir()] == [path.name], "no temporary file left behind"


def test_a_change_of_key_makes_the_texture_again(
    tmp_path: Path, builds: list[object], monkeypatch: pytest.MonkeyPatch
) -> None:
    cached_texture(*SMALL, directory=tmp_path)
    cached_texture(256, 128, 4, directory=tmp_path)  # another seed
    cached_texture(512, 256, 3, directory=tmp_path)  # another size
    assert len(builds) == 3
    version = sim_world.TEXTURE_VERSION
    monkeypatch.setattr(sim_world, "TEXTURE_VERSION", version + 1)
    cached_texture(*SMALL, directory=tmp_path)  # the generator's new version
    assert len(builds) == 4 and len(list(tmp_path.iterdir())) == 4
    cached_texture(*SMALL, directory=tmp_path)
    assert len(builds) == 4
    # A third version: the oldest file of that name goes, the other sizes and seeds stay.
    monkeypatch.setattr(sim_world, "TEXTURE_VERSION", version + 2)
    cached_texture(*SMALL, directory=tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert len(names) == 4 and sum(n.startswith("bridge-256x128-seed3-") for n in names) == 2
    newest = disk_cache.cache_path("bridge-256x128-seed3", texture_key(*SMALL), tmp_path).name
    monkeypatch.setattr(sim_world, "TEXTURE_VERSION", version)
    assert disk_cache.cache_path("bridge-256x128-seed3", texture_key(*SMALL), tmp_path).name not in names
    assert newest in names


def test_the_key_follows_the_generators_code(monkeypatch: pytest.MonkeyPatch) -> None:
    before = texture_key(*SMALL)
    monkeypatch.setattr(sim_world.inspect, "getsource", lambda f: f"edited {f.__name__}")
    after = texture_key(*SMALL)
    assert before["code"] != after["code"]
    assert {k: v for k, v in before.items() if k != "code"} == {k: v for k, v in after.items() if k != "code"}


@pytest.mark.parametrize(
    "damage",
    [
        lambda data: data[: len(data) // 2],  # cut short (a crash while copying it in)
        flip_middle_byte,  # a bit gone bad on disk
        lambda data: b"",
        lambda data: b"not a cache file" * 64,
    ],
    ids=["truncated", "one-byte-flipped", "empty", "garbage"],
)
def test_a_damaged_cache_is_logged_and_made_again(
    tmp_path: Path, builds: list[object], caplog: pytest.LogCaptureFixture, damage: object
) -> None:
    good = cached_texture(*SMALL, directory=tmp_path)
    path = disk_cache.cache_path("bridge-256x128-seed3", texture_key(*SMALL), tmp_path)
    path.write_bytes(damage(path.read_bytes()))  # type: ignore[operator]
    with caplog.at_level(logging.INFO, logger="teleview.sim.cache"):
        again = cached_texture(*SMALL, directory=tmp_path)
    assert len(builds) == 2 and np.array_equal(good, again)
    assert any("unusable" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)
    cached_texture(*SMALL, directory=tmp_path)
    assert len(builds) == 2, "the rewritten file is good"


def test_a_file_made_for_another_key_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.npz"
    disk_cache.write_image(path, {"a": 1}, np.zeros((2, 2, 3), np.uint8))
    assert disk_cache.read_image(path, {"a": 1}).shape == (2, 2, 3)
    with pytest.raises(disk_cache.CacheError, match="another key"):
        disk_cache.read_image(path, {"a": 2})


def test_an_unwritable_cache_still_gives_the_texture(
    tmp_path: Path, builds: list[object], caplog: pytest.LogCaptureFixture
) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache directory would be")
    with caplog.at_level(logging.INFO, logger="teleview.sim.cache"):
        image = cached_texture(*SMALL, directory=blocked / "teleview")
    assert image.shape == (128, 256, 3) and len(builds) == 1
    assert any("cannot cache it" in r.getMessage() for r in caplog.records)


def test_cache_dir_follows_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert disk_cache.cache_dir() == tmp_path / "teleview"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert disk_cache.cache_dir() == Path.home() / ".cache" / "teleview"


def test_the_world_is_made_in_the_background_and_reports_progress(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    release = threading.Event()

    def build() -> World:
        release.wait(10)
        return World(panorama=cached_texture(*SMALL, directory=tmp_path, progress=sim_world._log_progress))

    with caplog.at_level(logging.INFO, logger="teleview.sim"):
        future = sim_world.world_in_background(build)
        assert not future.done()  # the caller goes on at once
        release.set()
        world = future.result(10)
    assert world.panorama.shape == (128, 256, 3)
    lines = [r.getMessage() for r in caplog.records]
    assert "world texture: 0 % made, next: noise" in lines and "world texture: 100 % made" in lines
    assert any(line.startswith("simulated world: ready after") for line in lines)

    def broken() -> World:
        raise ValueError("no texture here")

    with caplog.at_level(logging.ERROR, logger="teleview.sim"):
        failed = sim_world.world_in_background(broken)
        with pytest.raises(ValueError, match="no texture here"):
            failed.result(10)
    assert any("cannot be made" in r.getMessage() for r in caplog.records)


def sources(world: World | Future[World], rig: RigConfig) -> SimSources:
    return SimSources(
        world=world, rig=rig, gimbal=lambda: IDENTITY_QUAT, zoom_mm=lambda: 5.0, body=lambda: IDENTITY_QUAT
    )


def test_sim_cameras_wait_for_the_world(world: World, rig: RigConfig) -> None:
    pending: Future[World] = Future()
    camera = make_camera("ptz", SimCamera(fps=50.0), sources=sources(pending, rig))
    camera.connect()
    frames: list[object] = []
    reader = threading.Thread(target=lambda: frames.append(camera.read()))
    reader.start()
    reader.join(0.3)  # a bound on how long the read may go on, not a synchronisation
    assert reader.is_alive() and not frames, "a frame before there is a world"
    pending.set_result(world)
    reader.join(10)
    assert not reader.is_alive() and frames and frames[0] is not None
    camera.disconnect()

    # Stopped while it waits: the read ends without a frame.
    waiting = make_camera("omni", SimCamera(), sources=sources(Future(), rig))
    waiting.connect()
    result: list[object] = []
    reader = threading.Thread(target=lambda: result.append(waiting.read()))
    reader.start()
    waiting.stop()
    reader.join(10)
    assert result == [None]

    # A world that could not be made is a camera error, which the stream retries and reports.
    failed: Future[World] = Future()
    failed.set_exception(OSError("disk full"))
    broken = make_camera("omni", SimCamera(), sources=sources(failed, rig))
    broken.connect()
    with pytest.raises(CameraError, match=r"no simulated world.*disk full"):
        broken.read()


def psnr(a: Image, b: Image) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return math.inf if mse == 0 else 10 * math.log10(255**2 / mse)


def test_fast_omni_render_matches_the_exact_one(world: World, rig: RigConfig) -> None:
    model = rig.omni.camera()
    render_omni(world, model, np.eye(3), np.zeros(3))  # the exact renderer's ray cache, made once
    fast_s, exact_s = [], []
    # Level; turned so the panorama's seam crosses a lens; pitched so a pole shows in both; nearly
    # straight up (the pole at a lens's centre).
    for yaw, pitch, roll in [(0, 0, 0), (math.pi, 0.3, 0.1), (2.0, -1.2, 0.5), (0.5, math.pi / 2 - 0.01, 0)]:
        r_wb = quat_to_matrix(quat_from_euler(yaw, pitch, roll))
        r_wo, centre = r_wb @ rig.omni.r_bo(), r_wb @ rig.omni.t_bo()
        started = time.perf_counter()
        fast = render_omni_fast(world, model, r_wo, centre)
        fast_s.append(time.perf_counter() - started)
        started = time.perf_counter()
        exact = render_omni(world, model, r_wo, centre)
        exact_s.append(time.perf_counter() - started)
        diff = cv2.absdiff(fast, exact)
        assert fast.shape == exact.shape == (1504, 3008, 3)
        assert psnr(fast, exact) >= 40, (yaw, pitch, roll, psnr(fast, exact))
        assert float(diff.mean()) <= 0.2, (yaw, pitch, roll, float(diff.mean()))
        outside = np.hstack([~model.front.field(1504, 1504), ~model.back.field(1504, 1504)])
        assert not fast[outside].any(), "black outside the lenses' field"
    print(
        f"\nomni render 3008x1504: fast {min(fast_s) * 1e3:.0f} ms, exact {min(exact_s) * 1e3:.0f} ms "
        f"(with its rays cached; PSNR >= 40 dB)"
    )
    assert min(fast_s) < min(exact_s)


def test_fast_omni_render_of_one_lens_and_of_a_plane(world: World) -> None:
    lens = insta360_air_lens().scaled(0.5)
    r = quat_to_matrix(quat_from_euler(0.7, 0.2, 0.0))
    fast, exact = render_omni_fast(world, lens, r, np.zeros(3)), render_omni(world, lens, r, np.zeros(3))
    assert fast.shape == exact.shape == (752, 752, 3) and psnr(fast, exact) >= 40
    # A world with an inspection plane, seen from a moved centre: the plane's cells on the grid too,
    # its edge exact.
    plane_world = World(panorama=world.panorama, plane=Plane(distance_m=3.0))
    dual = DualFisheye(front=lens, back=lens)
    for centre in (np.zeros(3), np.array([0.4, -0.5, 0.2])):
        fast = render_omni_fast(plane_world, dual, r, centre)
        assert psnr(fast, render_omni(plane_world, dual, r, centre)) >= 40
        assert not np.array_equal(fast, render_omni_fast(world, dual, r, centre))  # the plane is in it


def test_fast_ptz_render_matches_the_exact_one(world: World, rig: RigConfig) -> None:
    camera = rig.ptz.model()
    # Level; across the panorama's seam (yaw 180°), rolled and zoomed; nearly straight down and nearly
    # straight up (a pole in the view); zoomed in all the way.
    cases = [(0.3, -0.2, 0.0, 5.0), (math.pi, 0.0, 0.0, 5.0), (-3.14, 0.2, 0.1, 12.0)]
    cases += [(0.5, -math.pi / 2 + 0.01, 0.0, 5.0), (2.0, 1.45, 0.05, 5.0), (1.0, -0.5, 0.0, 50.0)]
    for yaw, pitch, roll, focal in cases:
        q = quat_from_euler(yaw, pitch, roll)
        fast, exact = render_ptz_fast(world, camera, q, focal), render_ptz(world, camera, q, focal)
        assert fast.shape == exact.shape == (1080, 1920, 3)
        assert psnr(fast, exact) >= 35, (yaw, pitch, roll, focal, psnr(fast, exact))
    # Another size than the camera's, and a world with an inspection plane (the exact path).
    q = quat_from_euler(0.4, -0.3, 0.0)
    small = render_ptz_fast(world, camera, q, 8.0, size=(333, 187))
    assert small.shape == (187, 333, 3)
    assert psnr(small, render_ptz(world, camera, q, 8.0, size=(333, 187))) >= 35
    # A view of the plane alone is one warp of its texture, as exact as the pixel-by-pixel render, from
    # any centre; one that sees past the plane's edge is rendered pixel by pixel.
    plane_world = World(panorama=world.panorama, plane=Plane(distance_m=3.0))
    for centre in (np.zeros(3), np.array([0.5, -1.0, 0.3])):
        fast = render_ptz_fast(plane_world, camera, q, 8.0, size=(320, 180), centre=centre)
        assert psnr(fast, render_ptz(plane_world, camera, q, 8.0, size=(320, 180), centre=centre)) >= 50
        k = camera.intrinsics(8.0, (320, 180))
        assert ptz_on_plane(plane_world, k, optical_rotation(q), centre, (320, 180)) is not None  # one warp
    along = quat_from_euler(math.pi / 2, 0.0, 0.0)  # looking east, along the plane: it is not in view
    k = camera.intrinsics(5.0, (320, 180))
    assert ptz_on_plane(plane_world, k, optical_rotation(along), np.zeros(3), (320, 180)) is None
    assert np.array_equal(
        render_ptz_fast(plane_world, camera, along, 5.0, size=(320, 180)),
        render_ptz(plane_world, camera, along, 5.0, size=(320, 180)),
    )


def test_a_lens_field_is_the_validity_unproject_gives() -> None:
    lens = insta360_air_lens()
    ys, xs = np.mgrid[0:1504:7, 0:1504:5]
    _, valid = lens.unproject(np.stack([xs, ys], axis=-1).astype(np.float64))
    assert np.array_equal(lens.field(1504, 1504)[::7, ::5], valid)
