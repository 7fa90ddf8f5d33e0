"""The operator page's study mode in headless Chromium: one tracking and one acquisition run with a
scripted input (the composites' pose follows a scripted path of the red dot over the task plane, as a
steering operator's would), the Cooper-Harper questions answered on the page; the results file holds each
run with the path, error area, time and rating the script made."""

from __future__ import annotations

import itertools
import math
import re
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import msgspec
import numpy as np
import pytest
from playwright.sync_api import Browser, Page, Playwright, sync_playwright

from teleview.common import keys, messages
from teleview.common.session import FRAMES, publisher
from teleview.common.study_tasks import attitude_towards
from teleview.harness.browser import CHROMIUM, CHROMIUM_ARGS
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port
from teleview.study.protocol import load_protocol
from teleview.study.results import read_results
from teleview.study.scoring import score_tracking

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
        self.pubs = {view: publisher(probe.session, keys.view("uav1", view), FRAMES) for view in keys.VIEWS}
        self.views = {"composite"}  # what is published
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
            for view in set(self.views):
                header = msgspec.structs.replace(header, view=view, predicting=view == "composite")
                self.pubs[view].put(self.jpeg, attachment=messages.encode(header))


def _serve(*args: str) -> Process:
    server = Process(args)
    server.wait_for("operator uav1: up", 60)
    return server


@pytest.fixture
def rig() -> Iterator[tuple[Probe, Composites, int, int]]:
    """The ground's side, scripted: a Zenoh peer listening, publishing composites, hearing commands."""
    port, http = free_port(), free_port()
    probe = Probe(listen=[f"tcp/{LOOPBACK}:{port}"])
    probe.watch(keys.gimbal_cmd("uav1"))
    probe.watch(keys.display_delay("uav1"))
    composites = Composites(probe)
    try:
        yield probe, composites, port, http
    finally:
        composites.stop.set()
        composites.thread.join(5)
        for pub in composites.pubs.values():
            pub.undeclare()
        probe.close()


@pytest.fixture
def study(
    rig: tuple[Probe, Composites, int, int], tmp_path: Path
) -> Iterator[tuple[Probe, Composites, str, Path]]:
    probe, composites, port, http = rig
    results = tmp_path / "study.jsonl"
    server = _serve("operator", "--connect", f"tcp/{LOOPBACK}:{port}", "--http", f"{LOOPBACK}:{http}",
                    "--study", str(results), "--participant", "P1")  # fmt: skip
    try:
        yield probe, composites, server.page_url(), results
    finally:
        code = server.stop(20)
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
    study: tuple[Probe, Composites, str, Path],
) -> None:
    probe, composites, url, results = study
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 450})
            page.goto(url)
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
    delays = [
        messages.decode(p, messages.DisplayDelay).delay_s
        for _, p, _ in probe.since(keys.display_delay("uav1"), 0)
    ]
    assert delays == [0.5, 0.5], delays  # the ground set to the delay picked on the page, at each start
    entered = next(
        t for t in np.linspace(0, REACH_S, 4001) if max(map(abs, to_bullseye(t))) <= ACQUISITION.desired_m
    )
    assert acquired["completed"] and acquired["time_s"] == pytest.approx(entered, abs=0.15)
    assert math.isclose(acquired["path"][-1][1], 0.0, abs_tol=1e-6)


#: A small session: one example, one check, one more example; the protocol's runs at one delay.
SESSION_PROTOCOL = """\
delays_s: [0.5]
calibration:
  examples: [{task: tracking, delay_s: 0.5, prediction: true, rating: 3}]
  checks: [{task: acquisition, delay_s: 1.0, prediction: false, start: left, rating: 5}]
  more_examples: [{task: acquisition, delay_s: 1.5, prediction: true, start: right, rating: 3}]
"""
#: The Cooper-Harper tree's answers to a rating.
ANSWERS = {3: ("yes", "yes", "yes", "3"), 5: ("yes", "yes", "no", "5"), 8: ("yes", "no", "8")}


def _fly(page: Page, composites: Composites, views: set[str], rating: int, saved: int) -> str:
    """The next case flown (stopped once running) and rated; the page's status after."""
    composites.views = views  # only these views have pictures: a run starts only on the case's own
    page.click("#study-start")
    page.wait_for_function("(window.televiewStats.study || {}).phase === 'running'", timeout=20_000)
    page.click("#study-stop")
    page.wait_for_function("(window.televiewStats.study || {}).phase === 'rating'", timeout=20_000)
    for answer in ANSWERS[rating]:
        page.click(f"#ch-{answer}")
    page.wait_for_function(f"window.televiewStats.studySaved === {saved}", timeout=20_000)
    return page.inner_text("#study-status")


def _session_page(pw: Playwright, url: str) -> tuple[Browser, Page]:
    browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    page = browser.new_page(viewport={"width": 800, "height": 450})
    page.goto(url)
    page.wait_for_selector("#study-next", state="visible", timeout=30_000)
    return browser, page


def test_a_session_calibrates_the_rater_sets_each_delay_unseen_and_goes_on_after_a_restart(
    rig: tuple[Probe, Composites, int, int], tmp_path: Path
) -> None:
    probe, composites, port, http = rig
    protocol, results = tmp_path / "small.yaml", tmp_path / "session.jsonl"
    protocol.write_text(SESSION_PROTOCOL)
    serve = ("study", "run", "--connect", f"tcp/{LOOPBACK}:{port}", "--http", f"{LOOPBACK}:{http}",
             "--protocol", str(protocol), "--participant", "B", "--results", str(results))  # fmt: skip
    server = _serve(*serve)
    first = load_protocol(protocol).conditions("B")[0]
    try:
        with sync_playwright() as pw:
            browser, page = _session_page(pw, server.page_url())
            assert page.inner_text("#study-next") == "next: calibration example 1 of 1: tracking"
            assert page.is_hidden("#study-pick")
            assert "baseline rating for this case is 3" in _fly(page, composites, {"composite"}, 3, 1)
            assert page.inner_text("#study-next") == "next: calibration check 1 of 1: acquisition"
            assert "round 1 not proficient" in _fly(page, composites, {"delayed"}, 8, 2)  # 3 off its 5
            assert page.inner_text("#study-next") == "next: calibration example 1 of 1: acquisition"
            _fly(page, composites, {"composite"}, 3, 3)
            assert "proficient in round 2" in _fly(page, composites, {"delayed"}, 5, 4)
            assert page.inner_text("#study-next") == f"next: run 1 of 6: {first.task}"
            page.keyboard.press("p")  # the participant cannot switch the view in a session
            _fly(page, composites, {"composite" if first.prediction else "delayed"}, 5, 5)
            shown = page.inner_text("body")
            assert not re.search(r"\d\.\d s|content age|PREDICTION|prediction off", shown), shown
            assert page.evaluate("window.televiewStats.lastContentAgeMs") is None
            browser.close()
        server.stop(20)  # as a crash would: the next start goes on where this one stopped
        server = _serve(*serve)
        with sync_playwright() as pw:
            browser, page = _session_page(pw, server.page_url())
            second = load_protocol(protocol).conditions("B")[1]
            assert page.inner_text("#study-next") == f"next: run 2 of 6: {second.task}"
            browser.close()
    finally:
        assert server.stop(20) == 0, server.tail()
    records = read_results(results)
    assert [(r["phase"], r["round"], r["baseline"]) for r in records] == [
        ("example", 1, 3), ("check", 1, 5), ("example", 2, 3), ("check", 2, 5), ("run", 0, None),
    ]  # fmt: skip
    assert [(r["delay_s"], r["prediction"]) for r in records] == [
        (0.5, True), (1.0, False), (1.5, True), (1.0, False), (first.delay_s, first.prediction),
    ]  # fmt: skip
    delays = [
        messages.decode(p, messages.DisplayDelay).delay_s
        for _, p, _ in probe.since(keys.display_delay("uav1"), 0)
    ]
    assert delays == [0.5, 1.0, 1.5, 1.0, first.delay_s], delays
