"""The simulated rig: texture, world, renderers and gimbal dynamics."""

from __future__ import annotations

import hashlib
import math
import queue
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.common.cameras import DualFisheye, ZoomPinhole, insta360_air_lens
from teleview.common.devices import SimCamera, SimGimbal
from teleview.common.geometry import R_BODY_OPTICAL, quat_from_euler, rotation_angle
from teleview.common.rig import RigConfig
from teleview.onboard.camera.sim import SimCameraDriver, SimSources
from teleview.onboard.gimbal.sim import SimGimbalDriver
from teleview.sim.gimbal_dynamics import GimbalDynamics, GimbalDynamicsConfig, measure
from teleview.sim.render import render_omni, render_ptz
from teleview.sim.world import World, default_world, load_texture, procedural_texture


def test_procedural_texture_is_deterministic() -> None:
    a = procedural_texture(1024, 512, seed=3)
    b = procedural_texture(1024, 512, seed=3)
    c = procedural_texture(1024, 512, seed=4)
    assert a.shape == (512, 1024, 3) and a.dtype == np.uint8
    assert hashlib.sha256(a.tobytes()).digest() == hashlib.sha256(b.tobytes()).digest()
    assert not np.array_equal(a, c)
    assert a.std() > 20  # textured, not flat


def test_any_image_file_can_be_the_world(tmp_path: Path) -> None:
    path = tmp_path / "scene.png"
    cv2.imwrite(str(path), np.full((64, 128, 3), (10, 200, 30), np.uint8))
    world = World(panorama=load_texture(path))
    view = render_ptz(world, ZoomPinhole(), quat_from_euler(0.3, 0.1, 0.0), 5.0, size=(64, 36))
    assert np.allclose(view.reshape(-1, 3).mean(axis=0), (10, 200, 30), atol=1)
    with pytest.raises(ValueError, match="cannot read texture image"):
        load_texture(tmp_path / "missing.png")
    with pytest.raises(ValueError, match="HxWx3 uint8"):
        World(panorama=np.zeros((10, 10), np.uint8))


def longitude_world() -> World:
    """A panorama whose blue channel is the longitude (0..255 over -180..180°) and red the latitude."""
    w, h = 2048, 1024
    lon = np.tile(np.linspace(0, 255, w), (h, 1))
    lat = np.tile(np.linspace(255, 0, h)[:, None], (1, w))
    return World(panorama=np.dstack([lon, np.zeros_like(lon), lat]).round().astype(np.uint8))


def test_ptz_render_looks_where_the_gimbal_points() -> None:
    world = longitude_world()
    for yaw_deg, pitch_deg in [(0, 0), (90, 0), (-45, 30), (135, -40)]:
        q = quat_from_euler(math.radians(yaw_deg), math.radians(pitch_deg), 0.0)
        view = render_ptz(world, ZoomPinhole(), q, 50.0, size=(64, 36))
        b, _, r = view[18, 32].astype(float)
        assert (b / 255 * 360 - 180) == pytest.approx(yaw_deg, abs=1.5)
        assert (r / 255 * 180 - 90) == pytest.approx(pitch_deg, abs=1.5)


def test_omni_render_looks_along_the_body_and_behind_it() -> None:
    world = longitude_world()
    model = DualFisheye(front=insta360_air_lens(), back=insta360_air_lens())
    img = render_omni(world, model, R_BODY_OPTICAL, np.zeros(3))
    assert img.shape == (1504, 3008, 3)
    front_lon = img[752, 752, 0] / 255 * 360 - 180
    assert front_lon == pytest.approx(0, abs=1.5)
    # 200 px right of the back lens's centre: behind and to the left, ~25° from straight behind.
    ray, _ = model.unproject(np.array([[1504 + 751.5 + 200, 751.5]]))
    expected = math.degrees(math.atan2(ray[0, 0], ray[0, 2]))  # body yaw of that ray
    back_lon = img[752, 1504 + 752 + 200, 0] / 255 * 360 - 180
    assert expected == pytest.approx(-155, abs=2)
    assert back_lon == pytest.approx(expected, abs=1.5)
    assert img[0, 0].sum() == 0  # outside the lens circle


def test_gimbal_rate_limit_lag_and_pitch_limits() -> None:
    cfg = GimbalDynamicsConfig(rate_limit_deg_s=60.0, lag_s=0.1, pitch_min_deg=-90, pitch_max_deg=30)
    g = GimbalDynamics(cfg)
    g.command_rate(200.0, 0.0)  # beyond the limit
    g.step(0.1)  # one time constant: ~63% of the limited rate
    assert math.degrees(g.state().rate[2]) == pytest.approx(60 * (1 - math.exp(-1)), rel=1e-6)
    for _ in range(100):
        g.step(0.01)
    assert math.degrees(g.state().rate[2]) == pytest.approx(60.0, rel=1e-3)
    g.command_rate(0.0, 100.0)
    for _ in range(200):
        g.step(0.01)
    assert g.pitch_deg == 30.0  # held at the limit
    assert g.state().rate[1] == pytest.approx(0.0, abs=1e-9) or abs(g.state().rate[0]) < 1e-9


def test_gimbal_angle_set_point_converges() -> None:
    g = GimbalDynamics(GimbalDynamicsConfig(lag_s=0.02))
    g.command_angle(170.0, -20.0)
    for _ in range(500):
        g.step(0.01)
    target = quat_from_euler(math.radians(170), math.radians(-20), 0.0)
    assert math.degrees(rotation_angle(g.state().q, target)) < 0.1
    g.command_angle(-170.0, -20.0)  # the short way round, through ±180°
    for _ in range(20):
        g.step(0.01)
    assert abs(g.yaw_deg) > 165


def test_imu_noise_has_the_configured_size() -> None:
    g = GimbalDynamics()
    rng = np.random.default_rng(0)
    state = g.state()
    errors = [math.degrees(rotation_angle(measure(state, rng, 0.5)[0], state.q)) for _ in range(2000)]
    # The angle of a 3-D Gaussian rotation with per-axis sigma s averages 2*sqrt(2/pi)*s (Maxwell).
    assert np.mean(errors) == pytest.approx(0.5 * 2 * math.sqrt(2 / math.pi), rel=0.05)
    assert measure(state, rng, 0.0)[0] is state.q


def test_dynamics_config_is_validated() -> None:
    with pytest.raises(ValueError, match="rate_limit_deg_s"):
        GimbalDynamicsConfig(rate_limit_deg_s=0)
    with pytest.raises(ValueError, match="pitch_min_deg"):
        GimbalDynamicsConfig(pitch_min_deg=40, pitch_max_deg=30)


def test_a_still_simulated_gimbal_is_rendered_once_though_its_imu_jitters() -> None:
    """The simulated PTZ renders where the gimbal truly points: the IMU's noise is in the readings, not in
    the picture, so a still gimbal's picture is rendered once (and its JPEG reused); a turn renders anew."""
    gimbal = SimGimbalDriver(SimGimbal(rate_hz=200.0, imu_noise_deg=0.05))
    readings: queue.Queue[np.ndarray] = queue.Queue()
    gimbal.on_attitude(lambda r: readings.put(r.q))
    gimbal.connect()
    try:
        seen = [readings.get(timeout=5) for _ in range(3)]
        truth = gimbal.pointing()
        assert all(rotation_angle(q, truth) > 0 for q in seen)  # every reading carries noise
        assert np.array_equal(gimbal.pointing(), truth)  # the true attitude does not
        sources = SimSources(
            world=default_world(),
            rig=RigConfig(),
            gimbal=gimbal.pointing,
            zoom_mm=lambda: 5.0,
            body=lambda: np.array([1.0, 0.0, 0.0, 0.0]),
        )
        camera = SimCameraDriver("ptz", SimCamera(fps=200.0), sources)
        camera.connect()
        first, second = camera.read(), camera.read()
        assert first is not None and second is not None
        assert second.image is first.image and second.capture_ns > first.capture_ns
        gimbal.set_rates(30.0, 0.0)
        moved = [readings.get(timeout=5) for _ in range(5)][-1]
        assert rotation_angle(moved, truth) > 0
        third = camera.read()
        assert third is not None and third.image is not first.image
    finally:
        gimbal.close()
