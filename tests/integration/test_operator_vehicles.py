"""One operator page server for several vehicles: a page picks the vehicle it shows and steers; two pages
steer two vehicles at once, each holding control of its own; the commands go to the picked vehicle's key
only. The vehicles' composites come from the test (a colour per vehicle); the page is headless Chromium."""

from __future__ import annotations

import contextlib
import http.client
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from playwright.sync_api import Page, sync_playwright

from teleview.common import keys, messages
from teleview.common.session import FRAMES, publisher
from teleview.harness.browser import CHROMIUM, CHROMIUM_ARGS
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, run_teleview

COLOURS = {"uav1": (0, 0, 255), "uav2": (255, 0, 0)}  # BGR: red for uav1, blue for uav2


def composite(vehicle: str, seq: int) -> tuple[bytes, bytes]:
    picture = np.zeros((180, 320, 3), np.uint8)
    picture[:] = COLOURS[vehicle]
    ok, jpeg = cv2.imencode(".jpg", picture)
    assert ok
    now = time.time_ns()
    header = messages.CompositeHeader(
        seq=seq, view="composite", mode="predictive", display_ns=now, publish_ns=now, ptz_capture_ns=now,
        content_age_s=0.0, rotation_deg=0.0, ptz_fraction=1.0, omni_fraction=0.0, empty_fraction=0.0,
        predicting=True, width=320, height=180,
    )  # fmt: skip
    return jpeg.tobytes(), messages.encode(header)


@contextlib.contextmanager
def serving(*operator_args: str) -> Iterator[tuple[Probe, str]]:
    """Two vehicles' composites at 10 Hz from the test's session, and the operator server for both: the
    probe, and the pilot's URL the operator printed."""
    port, http = free_port(), free_port()
    probe = Probe(listen=[f"tcp/{LOOPBACK}:{port}"])
    for vehicle in COLOURS:
        probe.watch(keys.gimbal_cmd(vehicle))
    pubs = {v: publisher(probe.session, keys.view(v, "composite"), FRAMES) for v in COLOURS}
    stop = threading.Event()

    def publish() -> None:
        seq = 0
        while not stop.wait(0.1):  # the ground's display rate, slowed down
            seq += 1
            for vehicle, pub in pubs.items():
                jpeg, header = composite(vehicle, seq)
                pub.put(jpeg, attachment=header)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    server = Process(
        ["operator", "--id", "uav1", "--vehicles", "uav2", "--connect", f"tcp/{LOOPBACK}:{port}",
         "--http", f"{LOOPBACK}:{http}", *operator_args]
    )  # fmt: skip
    try:
        server.wait_for(r"operator uav1: up", 60)
        yield probe, server.page_url()
    finally:
        stop.set()
        thread.join(5)
        code = server.stop(20)
        for pub in pubs.values():
            pub.undeclare()
        probe.close()
        assert code == 0, server.tail()


@pytest.fixture
def grounds() -> Iterator[tuple[Probe, str]]:
    with serving() as served:
        yield served


def centre_colour(page: Page) -> list[int]:
    """The canvas's pixel left of the centre's red dot, as RGB."""
    return list(
        page.evaluate(
            "(() => { const c = document.getElementById('view');"
            " const pixel = c.getContext('2d').getImageData(c.width / 4, c.height / 2, 1, 1);"
            " return Array.from(pixel.data.slice(0, 3)); })()"
        )
    )


def test_pages_pick_their_vehicle_and_steer_it_at_the_same_time(grounds: tuple[Probe, str]) -> None:
    probe, url = grounds
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            first, second = (browser.new_page(viewport={"width": 640, "height": 360}) for _ in range(2))
            for page in (first, second):
                page.goto(url)
                page.wait_for_function("window.televiewStats.lastVehicle === 'uav1'", timeout=60_000)
            assert first.evaluate("window.televiewStats.vehicles") == ["uav1", "uav2"]
            assert first.is_visible("#vehicle")
            red = centre_colour(first)
            assert red[0] > 200 and red[2] < 60, red  # uav1's picture
            first.select_option("#vehicle", "uav2")
            first.wait_for_function("window.televiewStats.lastVehicle === 'uav2'", timeout=30_000)
            blue = centre_colour(first)
            assert blue[2] > 200 and blue[0] < 60, blue  # uav2's picture now
            counts = {v: probe.count(keys.gimbal_cmd(v)) for v in COLOURS}
            first.keyboard.down("ArrowRight")
            probe.wait_count(keys.gimbal_cmd("uav2"), counts["uav2"] + 3, 20)
            assert probe.count(keys.gimbal_cmd("uav1")) == counts["uav1"], "the first page steered uav1"
            second.keyboard.down("ArrowLeft")  # the other page, on uav1, steers it meanwhile
            probe.wait_count(keys.gimbal_cmd("uav1"), counts["uav1"] + 3, 20)
            for page in (first, second):
                page.wait_for_function("window.televiewStats.controlHeld === true", timeout=10_000)
                page.keyboard.up("ArrowRight" if page is first else "ArrowLeft")
        finally:
            browser.close()
    yaws = {
        v: [messages.decode(b, messages.GimbalCommand).yaw for _, b, _ in probe.since(keys.gimbal_cmd(v), 0)]
        for v in COLOURS
    }
    assert max(yaws["uav2"]) > 0 and min(yaws["uav1"]) < 0, yaws  # right on uav2, left on uav1
    assert yaws["uav1"][-1] == yaws["uav2"][-1] == 0.0, yaws  # released: both stopped


def test_the_page_works_over_https_with_wss(tmp_path: Path) -> None:
    """``operator.tls`` with the station's certificate from ``teleview deploy certs``: the printed URL is
    https://, the page's socket wss://, the picture paints and a key steers."""
    certs = tmp_path / "certs"
    made = run_teleview(
        "deploy", "certs", "--out", str(certs), "--hosts", "ground", "--san", "ground=127.0.0.1"
    )
    assert made.returncode == 0, made.stderr
    with serving("--tls", f"cert={certs / 'ground.pem'},key={certs / 'ground.key'}") as (probe, url):
        assert url.startswith(f"https://{LOOPBACK}:"), url
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                # The deployment's own CA is not in this browser's store: its errors are let pass, the
                # connection is TLS all the same.
                page = browser.new_context(ignore_https_errors=True).new_page()
                page.goto(url)
                page.wait_for_function("window.televiewStats.framesPainted > 3", timeout=60_000)
                assert page.evaluate("location.protocol") == "https:"
                assert page.evaluate("window.televiewStats.socketUrl").startswith(f"wss://{LOOPBACK}:")
                cookie = next(c for c in page.context.cookies() if c["name"].startswith("teleview_session"))
                assert cookie["secure"] and cookie["httpOnly"] and cookie["sameSite"] == "Strict", cookie
                before = probe.count(keys.gimbal_cmd("uav1"))
                page.keyboard.down("ArrowRight")
                probe.wait_count(keys.gimbal_cmd("uav1"), before + 3, 20)
                page.keyboard.up("ArrowRight")
            finally:
                browser.close()
        plain = urllib.request.Request(url.replace("https://", "http://"))
        with pytest.raises((urllib.error.URLError, ConnectionError, http.client.HTTPException)):
            urllib.request.urlopen(plain, timeout=10)  # no plain HTTP beside it
