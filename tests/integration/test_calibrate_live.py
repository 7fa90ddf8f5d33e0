"""``teleview calibrate capture`` from the live cameras, as a user runs it: the onboard service's simulated
PTZ looks at a board in the scene, the test steers the gimbal across it (angle commands on Zenoh), the
capture saves the views that add what is missing and says what is still missing on the terminal and
on the operator page (headless Chromium); the views calibrate the PTZ. Frames of another size than
the rig's stop the capture with the reason."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from teleview.calibrate.fitting import Detection
from teleview.calibrate.ptz import calibrate_zoom
from teleview.cell.stereo import Calibration
from teleview.common import keys, messages
from teleview.common.board import Board
from teleview.harness.browser import CHROMIUM, CHROMIUM_ARGS
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, run_teleview

RIG = """\
onboard:
  ptz: {type: sim, fps: 8}
  omni: {type: sim, fps: 2}
  gimbal: {type: sim}
  sim_board: {board: "charuco:9x6,0.04,0.03", distance_m: 1.2}
"""
#: Where the gimbal is pointed, in turn (yaw, pitch in degrees): the board, 1.2 m ahead, into every part
#: of the 60° x 36° picture, and seen turned each way.
ATTITUDES = [(0, 0), (-20, -12), (0, -12), (20, -12), (-20, 0), (20, 0), (-20, 12), (0, 12), (20, 12),
             (10, 6), (-10, -6), (10, -6), (-10, 6)]  # fmt: skip
VIEWS = 8


@pytest.fixture
def vehicle(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """The onboard service with a board in its scene, reached at the returned endpoint."""
    rig = tmp_path / "rig.yaml"
    rig.write_text(RIG)
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    onboard = Process(["onboard", "--config", str(rig), "--listen", endpoint])
    try:
        onboard.wait_for("onboard uav1: up", 60)
        yield endpoint, rig
    finally:
        assert onboard.stop(30) == 0, onboard.tail()


def _steer(endpoint: str, done: threading.Event) -> threading.Thread:
    """Angle commands at 10 Hz, each attitude held 3 s, the list twice at most, until ``done``."""

    def run() -> None:
        probe = Probe([endpoint], mode="client")
        try:
            for yaw, pitch in ATTITUDES * 2:
                end = time.monotonic() + 3.0
                while time.monotonic() < end and not done.is_set():
                    cmd = messages.GimbalCommand(sent_ns=time.time_ns(), mode="angle", yaw=yaw, pitch=pitch)
                    probe.put(keys.gimbal_cmd("uav1"), messages.encode(cmd))
                    done.wait(0.1)
        finally:
            probe.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_a_live_capture_saves_what_is_missing_and_says_so_on_the_page(
    vehicle: tuple[str, Path], tmp_path: Path
) -> None:
    endpoint, rig = vehicle
    http, station = free_port(), f"tcp/{LOOPBACK}:{free_port()}"
    views = tmp_path / "views"
    # The capture runs on the ground station: the operator's server hears it there (peers on loopback pass
    # nothing on between two others; a deployment's router does).
    capture = Process([
        "calibrate", "capture", "--camera", "ptz", "--zooms", "5", "--views", str(VIEWS), "--tilt-deg", "10",
        "--config", str(rig), "--connect", endpoint, "--listen", station, "--out", str(views),
        "--timeout", "150",
    ])  # fmt: skip
    capture.wait_for("calibrate uav1: up", 60)
    operator = Process(
        ["operator", "--config", str(rig), "--connect", station, "--http", f"{LOOPBACK}:{http}"]
    )
    done = threading.Event()
    steering = _steer(endpoint, done)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            operator.wait_for("operator uav1: up", 60)
            page = browser.new_page(viewport={"width": 640, "height": 360})
            page.goto(operator.page_url())
            capture.wait_for(r"calibrate capture: saved ptz_z5_000\.png", 90)
            page.wait_for_function("(window.televiewStats.calibration || {}).saved >= 1", timeout=30_000)
            partial = page.evaluate("window.televiewStats.calibration")
            assert partial["camera"] == "ptz" and partial["step"] == "5 mm" and partial["missing"], partial
            assert capture.wait(180) == 0, capture.tail()
            page.wait_for_function("(window.televiewStats.calibration || {}).done === true", timeout=30_000)
            panel = page.inner_text("#calibration")
            assert f"{VIEWS}/{VIEWS} views: done" in panel, panel
        finally:
            done.set()
            browser.close()
            assert operator.stop(20) == 0, operator.tail()
    steering.join(10)
    lines = "\n".join(capture.lines)
    assert "missing: the board in the" in lines and "5 mm: 1/8 views" in lines, lines
    assert f"calibrate capture: {VIEWS} views of charuco:9x6,0.04,0.03" in lines
    meta = json.loads((views / "capture.json").read_text())
    assert meta["camera"] == "ptz" and len(meta["views"]) == VIEWS
    assert {v["zoom_mm"] for v in meta["views"]} == {5.0}
    yaws = {round(v["attitude_deg"][0]) for v in meta["views"]}  # where the test pointed the gimbal
    assert len(yaws) >= 3 and yaws <= {a for a, _ in ATTITUDES}, yaws
    board = Board.parse(meta["board"])
    points, found = board.points(), []
    for view in meta["views"]:
        detected = board.detect(cv2.imread(str(views / view["file"]), cv2.IMREAD_GRAYSCALE))
        assert detected is not None, view
        found.append(Detection(view["file"], points[detected[0]], detected[1]))
    fit = calibrate_zoom(found, (1920, 1080), 5.0)
    true_fx = 5.0e-3 / 3.0e-6
    assert abs(fit.result.k[0, 0] / true_fx - 1) < 0.01, fit.result.k  # from compressed live video


def test_frames_of_another_size_than_the_rigs_stop_the_capture(
    vehicle: tuple[str, Path], tmp_path: Path
) -> None:
    endpoint, _ = vehicle
    other = tmp_path / "other.yaml"
    other.write_text("ptz: {width: 1280, height: 720}\n")
    capture = Process(["calibrate", "capture", "--camera", "ptz", "--zooms", "5", "--config", str(other),
                       "--connect", endpoint, "--out", str(tmp_path / "v"), "--timeout", "60"])  # fmt: skip
    assert capture.wait(90) == 2, capture.tail()
    assert "the PTZ frames are 1920x1080, the rig's 1280x720" in capture.tail(), capture.tail()


def test_a_live_capture_of_the_stereo_pair_calibrates_it(tmp_path: Path) -> None:
    """The stereo source's side-by-side JPEG pairs come from the test (rendered through a known pair, each
    held for a moment as a board is); the capture keeps the pairs that add coverage, the calibration from
    them gives the baseline."""
    from teleview.calibrate.stereo_pair import cell_pair, render_stereo_views  # noqa: PLC0415

    truth = cell_pair()
    pairs = []
    for left, right in render_stereo_views(truth, Board.parse("charuco:9x6,0.04,0.03"), 30, seed=5):
        ok, jpeg = cv2.imencode(".jpg", np.hstack([left.image, right.image]), [cv2.IMWRITE_JPEG_QUALITY, 95])
        assert ok
        pairs.append(jpeg.tobytes())
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    source = Probe(listen=[endpoint])
    views = tmp_path / "pairs"
    capture = Process(["calibrate", "capture", "--camera", "stereo", "--views", "12", "--connect", endpoint,
                       "--out", str(views), "--timeout", "120"])  # fmt: skip
    try:
        capture.wait_for("calibrate cell1: up", 60)
        for jpeg in pairs:  # each pair held 0.6 s: seen steady in two looks or more
            for _ in range(6):
                if capture.proc.poll() is not None:
                    break
                source.put(keys.stereo("cell1"), jpeg)
                time.sleep(0.1)  # the stereo source's frame period, slowed down
        code = capture.wait(60)
    finally:
        source.close()
    assert code == 0, capture.tail()
    assert "calibrate capture: saved left_000.png, right_000.png" in "\n".join(capture.lines)
    calib = tmp_path / "stereo.yaml"
    done = run_teleview("calibrate", "stereo", "--views", str(views), "--out", str(calib))
    assert done.returncode == 0, done.stderr
    baseline = float(np.linalg.norm(Calibration.load(calib).t))
    assert abs(baseline / truth.baseline_m - 1) < 0.02, baseline
