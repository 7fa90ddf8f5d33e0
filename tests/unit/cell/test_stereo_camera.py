"""The stereo camera interface and its drivers: side-by-side pairs, the simulated eye-in-hand pair on the
arm's reported pose, the V4L2 driver's errors (no device exists here), and the delay line."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.cell.camera.base import StereoCameraError, side_by_side, split
from teleview.cell.camera.factory import make_stereo_camera
from teleview.cell.camera.sim import SimStereoCamera
from teleview.cell.camera.v4l2 import V4l2StereoCamera
from teleview.cell.sim_cell import SimCell
from teleview.cell.stereo_source import StereoSource
from teleview.common import keys, messages
from teleview.common.cell_devices import StereoCameraConfig, V4l2StereoConfig, stereo_camera_flag
from teleview.common.config import ConfigError, convert
from teleview.common.sections import StereoSourceConfig
from teleview.harness.processes import LOOPBACK, Probe, free_port


def test_side_by_side_round_trips_and_refuses_odd_shapes() -> None:
    left = np.zeros((4, 6, 3), np.uint8)
    right = np.full((4, 6, 3), 9, np.uint8)
    back = split(side_by_side(left, right))
    assert np.array_equal(back[0], left) and np.array_equal(back[1], right)
    with pytest.raises(StereoCameraError, match="even width"):
        split(np.zeros((4, 7, 3), np.uint8))
    with pytest.raises(StereoCameraError, match="the halves differ"):
        side_by_side(left, right[:, :5])


def test_the_sim_camera_renders_the_pose_the_arm_reported_with_its_time() -> None:
    cell = SimCell(size=(320, 240), focal_px=400.0, noise=0.0)
    camera = SimStereoCamera(cell)
    camera.connect()
    pose = np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0])
    camera.arm_at(pose, 123_456_789)
    pair = camera.read()
    assert pair is not None and pair.capture_ns == 123_456_789
    expected = cell.render(pose)
    assert np.array_equal(pair.left, expected[0]) and np.array_equal(pair.right, expected[1])
    assert not np.array_equal(pair.left, pair.right)  # two viewpoints, a baseline apart
    # Brightness is the scene's light.
    cell.brightness = 0.5
    camera.arm_at(pose, 2)
    dim = camera.read()
    assert dim is not None and abs(dim.left.mean() - pair.left.mean() * 0.5) < 1.0


def test_stop_ends_a_blocked_read() -> None:
    camera = SimStereoCamera(SimCell(size=(64, 48), focal_px=80.0))
    got: list[object] = []
    reader = threading.Thread(target=lambda: got.append(camera.read()))
    reader.start()
    camera.stop()
    reader.join(2.0)
    assert not reader.is_alive() and got == [None]


def test_v4l2_names_the_missing_device() -> None:
    camera = V4l2StereoCamera("/dev/video-teleview-missing-left", "/dev/video-teleview-missing-right")
    with pytest.raises(StereoCameraError, match="/dev/video-teleview-missing-left does not exist"):
        camera.connect()
    assert camera.read() is None  # nothing opened, nothing read
    camera.disconnect()


def write_video(path: Path, frames: list[np.ndarray]) -> None:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (w, h))
    assert writer.isOpened()
    for frame in frames:
        writer.write(frame)
    writer.release()


def frames_of(cell: SimCell, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [cell.render(np.array([0.3 + 0.01 * i, 0.1, 0.4, 0.0, 0.0, 0.0])) for i in range(n)]


def read_files(path: str) -> cv2.VideoCapture:
    return cv2.VideoCapture(path)


def test_the_v4l2_driver_splits_one_device_and_pairs_two(tmp_path: Path) -> None:
    """The driver's grab/retrieve path on OpenCV's file reader (no V4L2 device exists here)."""
    cell = SimCell(size=(320, 240), focal_px=400.0, noise=0.0)
    pairs = frames_of(cell, 3)
    write_video(tmp_path / "sbs.avi", [side_by_side(left, right) for left, right in pairs])
    write_video(tmp_path / "left.avi", [left for left, _ in pairs])
    write_video(tmp_path / "right.avi", [right for _, right in pairs])
    for camera in (
        V4l2StereoCamera(str(tmp_path / "sbs.avi"), width=320, height=240, capture=read_files),
        V4l2StereoCamera(
            str(tmp_path / "left.avi"), str(tmp_path / "right.avi"), width=320, height=240, capture=read_files
        ),
    ):
        camera.connect()
        try:
            for left, right in pairs:
                pair = camera.read()
                assert pair is not None and pair.left.shape == (240, 320, 3)
                assert np.abs(pair.left.astype(int) - left).mean() < 3  # MJPG is lossy
                assert np.abs(pair.right.astype(int) - right).mean() < 3
                assert abs(pair.capture_ns - time.time_ns()) < 1_000_000_000
            with pytest.raises(StereoCameraError, match="stopped delivering frames"):
                camera.read()
        finally:
            camera.disconnect()
    write_video(tmp_path / "small.avi", [left[:120, :160] for left, _ in pairs])
    mismatched = V4l2StereoCamera(str(tmp_path / "left.avi"), str(tmp_path / "small.avi"), capture=read_files)
    mismatched.connect()
    with pytest.raises(StereoCameraError, match="the halves must match"):
        mismatched.read()
    mismatched.disconnect()


def test_the_factory_picks_the_driver_the_config_names() -> None:
    """One factory shape: the tagged config's ``type`` picks the driver; ``--camera`` spells a config."""
    assert isinstance(make_stereo_camera(stereo_camera_flag("sim")), SimStereoCamera)
    one = make_stereo_camera(V4l2StereoConfig(left="/dev/video4", width=640, height=480))
    assert isinstance(one, V4l2StereoCamera) and one.devices == ["/dev/video4"] and one.width == 640
    two = make_stereo_camera(stereo_camera_flag("v4l2:/dev/video4,/dev/video6"))
    assert isinstance(two, V4l2StereoCamera) and two.devices == ["/dev/video4", "/dev/video6"]
    typed = convert({"type": "v4l2", "left": "/dev/video2", "fps": 5}, StereoCameraConfig)
    assert isinstance(typed, V4l2StereoConfig) and typed.fps == 5 and typed.right is None
    for bad in ("usb", "v4l2:", "v4l2:a,", "v4l2:a,b,c"):
        with pytest.raises(ValueError, match="sim, v4l2:DEV or v4l2:LEFT,RIGHT"):
            stereo_camera_flag(bad)
    with pytest.raises(ConfigError, match="type"):
        convert({"type": "usb"}, StereoCameraConfig)


def test_the_stereo_source_reports_its_pairs_in_its_health() -> None:
    """The source on the service skeleton: its health counts what it captured and published."""
    camera = SimStereoCamera(SimCell(size=(160, 120), focal_px=200.0))
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    source = StereoSource(StereoSourceConfig(cell="cell3"), camera, listen=[endpoint])
    source.start()
    probe = Probe([endpoint])
    health = keys.health("cell3", "stereo-source")
    try:
        probe.watch(health)
        camera.arm_at(np.array([0.3, 0.1, 0.4, 0.0, 0.0, 0.0]), time.time_ns())

        wait_for_count(probe, health, "published", 1, 10)
    finally:
        probe.close()
        source.close()
    assert source.session is None and source.captured == source.published == 1


def test_a_camera_that_stops_delivering_is_reopened_with_backoff(tmp_path: Path) -> None:
    """The V4L2 driver over a three-frame file (no device exists here): at its end the camera "stops
    delivering"; the source closes it, waits and opens it again, and goes on publishing, counting each
    reopening in its health."""
    cell = SimCell(size=(160, 120), focal_px=200.0, noise=0.0)
    write_video(tmp_path / "sbs.avi", [side_by_side(left, right) for left, right in frames_of(cell, 3)])
    camera = V4l2StereoCamera(str(tmp_path / "sbs.avi"), width=160, height=120, capture=read_files)
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    source = StereoSource(StereoSourceConfig(cell="cell4"), camera, listen=[endpoint], retry_s=(0.05, 0.2))
    source.start()
    probe = Probe([endpoint])
    health = keys.health("cell4", "stereo-source")
    try:
        probe.watch(health)

        wait_for_count(probe, health, "reconnects", 2, 20)
    finally:
        probe.close()
        source.close()
    assert source.reconnects >= 2 and source.published > 3  # more than the file holds: it went on


def wait_for_count(probe: Probe, health: str, counter: str, at_least: int, timeout_s: float) -> None:
    """Until a health message on ``health`` counts ``at_least`` in its ``counter``."""

    def counted() -> bool:
        return any(
            int(messages.decode(b, messages.Health).commands[counter]) >= at_least
            for _, b, _ in probe.since(health, 0)
        )

    probe.wait_until(counted, timeout_s, f"the source's health counting {at_least} {counter}")
