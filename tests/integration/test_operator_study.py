"""The operator page's study mode in headless Chromium: one tracking and one acquisition run with a
scripted input (the composites' pose follows a scripted path of the red dot over the task plane, as a
steering operator's would), the Cooper-Harper questions answered on the page; the results file holds each
run with the path, error area, time and rating the script made."""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from playwright.sync_api import Page, sync_playwright

from teleview.common import keys, messages
from teleview.common.session import FRAMES, publisher
from teleview.common.study_tasks import attitude_towards
from teleview.common.testing import LOOPBACK, Probe, Process, free_port
from teleview.demo.browser import CHROMIUM, CHROMIUM_ARGS
from teleview.ground.study.protocol import load_protocol
from teleview.ground.study.results import read_results
from teleview.ground.study.scoring import score_tracking

PROTOCOL = load_protocol(None)
TRACKING, ACQUISITION = PROTOCOL.tasks()
D = PROTOCOL.settings().distance_m
TRACK_S, BELOW_M = 6.0, 0.06  # the scripted dot: along the line in 6 s, 6 cm below its level
REACH_S = 2.0  # the scripted dot: from the acquisition's start to the bullseye in 2 s


def along_line(t: float) -> tuple[float, float]:
    """The scripted dot ``t`` s into the tracking run: left to right, ``BELOW_M`` under the line's level."""
    u = -TRACKING.half_length_m + 2 * TRACKING.half_length_m * min(max(t, 0.0), TRACK_S * 1.2) / TRACK_S
    stretch = min(len(TRACKING.levels) - 1, int((u + TRACKING.half_length_m) / (2 * TRACKING.half_length_m)
                                                  * len(TRACKING.levels)))  # fmt: skip
    return u, TRACKING.levels[max(stretch, 0)] + BELOW_M


def to_bullseye(t: float) -> tuple[float, float]:
    u0, v0 = ACQUISITION.start("left")
    s = min(max(t, 0.0) / REACH_S, 1.0)
    return u0 * (1 - s), v0 * (1 - s)


class Composites:
    """Composites at 20 Hz whose pose is the script's: ``path(t)`` from when ``go`` is set, the path's
    start before."""

    def __init__(self, probe: Probe) -> None:
        self.pub = publisher(probe.session, keys.view("uav1", "composite"), FRAMES)
        self.path: Callable[[float], tuple[float, float]] = along_line
        self.go_at: float | None = None
        self.stop = threading.Event()
        ok, jpeg = cv2.imencode(".jpg", np.full((180, 320, 3), 128, np.uint8))
        assert ok
        self.jpeg = jpeg.tobytes()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        seq = 0
        while not self.stop.wait(0.05):
            seq += 1
            t = 0.0 if self.go_at is None else time.monotonic() - self.go_at
            yaw, pitch = attitude_towards(self.path(t), D)
            now = time.time_ns()
            header = messages.CompositeHeader(
                seq=seq, view="composite", mode="predictive", display_ns=now, publish_ns=now,
                ptz_capture_ns=now, content_age_s=0.0, rotation_deg=0.0, ptz_fraction=1.0, omni_fraction=0.0,
                empty_fraction=0.0, predicting=True, width=320, height=180, yaw_deg=yaw, pitch_deg=pitch,
            )  # fmt: skip
            self.pub.put(self.jpeg, attachment=messages.encode(header))


@pytest.fixture
def study(tmp_path: Path) -> Iterator[tuple[Probe, Composites, int, Path]]:
    port, http = free_port(), free_port()
    probe = Probe(listen=[f"tcp/{LOOPBACK}:{port}"])
    probe.watch(keys.gimbal_cmd("uav1"))
    composites = Composites(probe)
    results = tmp_path / "study.jsonl"
    server = Process(["operator", "--connect", f"tcp/{LOOPBACK}:{port}", "--http", f"{LOOPBACK}:{http}",
                      "--study", str(results), "--participant", "P1"])  # fmt: skip
    try:
        server.wait_for("operator uav1: up", 60)
        yield probe, composites, http, results
    finally:
        composites.stop.set()
        composites.thread.join(5)
        code = server.stop(20)
        composites.pub.undeclare()
        probe.close()
        assert code == 0, server.tail()


def _run(page: Page, composites: Composites, task: str, path: Callable[[float], tuple[float, float]]) -> None:
    composites.path, composites.go_at = path, None
    page.select_option("#study-task", task)
    page.click("#study-start")
    page.wait_for_function("(window.televiewStats.study || {}).phase === 'running'", timeout=20_000)
    composites.go_at = time.monotonic()  # the script starts with the run
    page.wait_for_function("(window.televiewStats.study || {}).phase === 'rating'", timeout=60_000)
    composites.go_at = None


def test_a_tracking_and_an_acquisition_run_are_logged_scored_and_rated(
    study: tuple[Probe, Composites, int, Path],
) -> None:
    probe, composites, http, results = study
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 450})
            page.goto(f"http://{LOOPBACK}:{http}/")
            page.wait_for_selector("#study", state="visible", timeout=30_000)
            _run(page, composites, "tracking", along_line)
            assert "desired" in page.inner_text("#study-status")
            for answer in ("#ch-yes", "#ch-yes", "#ch-no", "#ch-5"):  # satisfactory? no: then 5
                page.click(answer)
            page.wait_for_function("window.televiewStats.studySaved === 1", timeout=20_000)
            _run(page, composites, "acquisition:left", to_bullseye)
            for answer in ("#ch-yes", "#ch-yes", "#ch-yes", "#ch-2"):
                page.click(answer)
            page.wait_for_function("window.televiewStats.studySaved === 2", timeout=20_000)
        finally:
            browser.close()
    commands = [
        messages.decode(p, messages.GimbalCommand) for _, p, _ in probe.since(keys.gimbal_cmd("uav1"), 0)
    ]
    start = attitude_towards(TRACKING.start(), D)
    assert any(c.mode == "angle" and c.yaw == pytest.approx(start[0]) and c.pitch == pytest.approx(start[1])
               for c in commands), commands  # fmt: skip
    tracked, acquired = read_results(results)
    assert tracked["operator"] == "P1" and tracked["task"] == "tracking" and tracked["rating"] == 5
    assert len(tracked["answers"]) == 3 and tracked["answers"][-1].endswith("no")
    assert tracked["completed"] and tracked["time_s"] == pytest.approx(TRACK_S, abs=0.25)
    script = [(t, *along_line(t)) for t in np.linspace(0, TRACK_S, 2000)]
    expected = score_tracking(TRACKING, script, 0, D, 1666.667).error_area_px2
    assert tracked["error_area_px2"] == pytest.approx(expected, rel=0.08), (
        tracked["error_area_px2"],
        expected,
    )
    u = [p[1] for p in tracked["path"]]
    assert u[0] == pytest.approx(-TRACKING.half_length_m, abs=0.05) and all(
        b >= a - 1e-9 for a, b in itertools.pairwise(u)
    )
    assert acquired["task"] == "acquisition" and acquired["start"] == "left" and acquired["rating"] == 2
    entered = next(
        t for t in np.linspace(0, REACH_S, 4001) if max(map(abs, to_bullseye(t))) <= ACQUISITION.desired_m
    )
    assert acquired["completed"] and acquired["time_s"] == pytest.approx(entered, abs=0.15)
    assert math.isclose(acquired["path"][-1][1], 0.0, abs_tol=1e-6)
