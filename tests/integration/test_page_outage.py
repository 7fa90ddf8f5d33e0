"""The radio goes down for 3 s under a page that composes from the vehicle's H.264 (the page path, in
headless Chromium with WebGL2): the page shows no corrupt picture, and it resumes within 1 s of the first
keyframe that reaches it after the return. The operator server takes the video over the radio as a
station's would; the pilot holds a key throughout, so the pictures after the return point elsewhere than
the last one before it."""

from __future__ import annotations

import base64
import time
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from playwright.sync_api import Page, sync_playwright

from teleview.common import chunks, keys, messages
from teleview.common.geometry import R_BODY_OPTICAL, matrix_to_quat
from teleview.common.netem import PROFILES, Link, ToxiproxyServer
from teleview.ground.video_decoder import StreamDecoder
from teleview.harness.browser import CHROMIUM, WEBGL_ARGS, normal_priority_for_children
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port, onboard_and_ground, proxied_link

V = "uav1"
PTZ = keys.camera(V, "ptz", "h264")
OUTAGE_S = 3.0
VIEWPORT = {"width": 640, "height": 360}


@dataclass
class PageRadio:
    ground_link: Link  # the ground's Zenoh link to the drone
    station_link: Link  # the operator server's
    drone: Probe  # beside the drone: the PTZ stream as it left it
    page: Page

    def set_up(self, up: bool) -> None:
        self.ground_link.set_enabled(up)
        self.station_link.set_enabled(up)


@pytest.fixture
def radio(toxiproxy: ToxiproxyServer) -> Iterator[PageRadio]:
    wifi = PROFILES["wifi-good"]
    with onboard_and_ground(toxiproxy, "page-radio-ground", wifi, onboard_args=["--ptz-fps", "15"]) as cell:
        station = proxied_link(toxiproxy, "page-radio-station", cell.onboard_port)
        station.apply(wifi)
        http = free_port()
        web = Process(
            ["operator", "--connect", cell.ground_endpoint, "--connect", station.endpoint,
             "--http", f"{LOOPBACK}:{http}"]
        )  # fmt: skip
        drone = None
        try:
            web.wait_for("operator uav1: up", 60)
            drone = Probe([cell.onboard_endpoint])
            drone.watch(PTZ)
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, args=WEBGL_ARGS)
                page = browser.new_context(viewport=VIEWPORT).new_page()
                page.goto(web.page_url())
                page.wait_for_function("window.televiewStats.framesPainted > 10", timeout=90_000)
                normal_priority_for_children("chromium")
                yield PageRadio(cell.link, station, drone, page)
                browser.close()
        finally:
            if drone is not None:
                drone.close()
            assert web.stop(30) == 0, web.tail()


def _ptz(page: Page) -> dict:
    return dict(page.evaluate("window.televiewPagePath.stats().streams.ptz"))


def _clean_pictures(drone: Probe, size: tuple[int, int]) -> dict[int, np.ndarray]:
    """The PTZ stream as it left the drone, decoded as the ground decodes it: each picture, by number."""
    assembler, decoder, pictures = chunks.Assembler(), StreamDecoder("ptz", lambda _reason: None), {}
    for _, piece, attachment in drone.since(PTZ, 0):
        whole = assembler.add(messages.decode(attachment or b"", messages.FrameHeader), piece)
        if whole is not None and not whole[0].repeat:
            picture = decoder.feed(whole[0], whole[1], size=size)
            if picture is not None:
                pictures[whole[0].seq] = picture
    return pictures


def _shown_as_captured(page: Page) -> tuple[int, np.ndarray] | None:
    """The picture the page shows, held and drawn at its own capture attitude (BGR), and its number."""
    page.evaluate("window.televiewPagePath.hold(true)")
    try:
        shown = page.evaluate("window.televiewPagePath.shown.ptz")
        rotation = np.array(shown["rotation"], np.float64).reshape(3, 3)
        q = [float(v) for v in matrix_to_quat(rotation @ R_BODY_OPTICAL.T)]
        shot = page.evaluate("(q) => window.televiewPagePath.snapshot(q)", q)
    finally:
        page.evaluate("window.televiewPagePath.hold(false)")
    if shot is None or shot["seq"] != shown["frame_seq"]:
        return None
    rgba = np.frombuffer(base64.b64decode(shot["rgba"]), np.uint8).reshape(shot["height"], shot["width"], 4)
    return shown["frame_seq"], np.ascontiguousarray(rgba[..., 2::-1])


def test_the_page_shows_nothing_corrupt_and_resumes_at_the_first_keyframe(radio: PageRadio) -> None:
    r, page = radio, radio.page
    assert page.evaluate("window.televiewStats.path") == "page", page.evaluate(
        "window.televiewStats.pathReason"
    )
    page.keyboard.down("ArrowRight")  # held throughout: the gimbal turns whenever commands reach it
    try:
        page.wait_for_function("window.televiewStats.paints.slice(-1)[0].follows !== 'none'", timeout=10_000)
        page.wait_for_timeout(1000)
        before = page.evaluate("window.televiewPagePath.shown.ptz.frame_seq")
        errors_before = _ptz(page)["errors"]
        down = time.monotonic()
        r.set_up(False)
        r.drone.wait_until(lambda: time.monotonic() - down >= OUTAGE_S, OUTAGE_S + 1, "the outage to last")
        last_before = page.evaluate("window.televiewPagePath.shown.ptz.frame_seq")
        up_ms = time.time() * 1000
        r.set_up(True)
        page.wait_for_function(
            f"window.televiewPagePath.stats().streams.ptz.keyframes.some((k) => k.atMs > {up_ms})",
            timeout=10_000,
        )
        keyframe = next(k for k in _ptz(page)["keyframes"] if k["atMs"] > up_ms)
        page.wait_for_function(
            f"window.televiewStats.paints.some((p) => p.seq >= {keyframe['seq']})", timeout=5_000
        )
        resumed = next(p for p in page.evaluate("window.televiewStats.paints") if p["seq"] >= keyframe["seq"])
        scores = []
        for _ in range(12):  # the pictures shown after the return, each as it was captured
            page.wait_for_timeout(200)
            shown = _shown_as_captured(page)
            if shown is not None and shown[0] >= keyframe["seq"]:
                scores.append(shown)
            if len(scores) == 4:
                break
        paints = page.evaluate("window.televiewStats.paints")
        stats = page.evaluate("window.televiewPagePath.stats()")
    finally:
        page.keyboard.up("ArrowRight")
    resume_s = (resumed["paintNs"] / 1e6 - keyframe["atMs"]) / 1000
    print(
        f"page path, {OUTAGE_S:g} s outage: frames {before}..{last_before} before it, the first keyframe "
        f"after the return is frame {keyframe['seq']}, {(keyframe['atMs'] - up_ms) / 1000:.2f} s after it; "
        f"painted {resume_s:.3f} s after that keyframe came. PTZ stream: {stats['streams']['ptz']}"
    )
    assert resume_s <= 1.0, resume_s
    # Nothing corrupt: no picture between the last before the gap and the keyframe after it is shown (one
    # decoded without its reference would be), and the decoder reported no error.
    between = sorted({p["seq"] for p in paints if last_before < p["seq"] < keyframe["seq"]})
    assert not between, f"pictures shown that came before the keyframe after the gap: {between}"
    # A picture that came before the gap but was not yet due when it began is decoded on its reference, the
    # picture before it; one of after the gap, before the keyframe, would be decoded without it.
    seqs = set(stats["decodedSeqs"]["ptz"])  # the last 64 decoded: the oldest of them cannot be judged
    decoded = [s for s in seqs if last_before < s < keyframe["seq"] and s - 1 not in seqs and s > min(seqs)]
    assert not decoded, f"pictures decoded without their reference, after the gap: {decoded}"
    assert stats["streams"]["ptz"]["errors"] == errors_before and stats["malformed"] == 0, stats
    assert stats["streams"]["ptz"]["gaps"] >= 1, stats["streams"]["ptz"]
    # And each picture shown after it is what a clean decoder makes of the stream as it left the drone, and
    # not the stale picture from before the outage.
    clean = _clean_pictures(r.drone, (VIEWPORT["width"], VIEWPORT["height"]))
    stale = clean[max(s for s in clean if s <= last_before)]
    figures = [
        (seq, round(cv2.PSNR(shot, clean[seq]), 1), round(cv2.PSNR(shot, stale), 1)) for seq, shot in scores
    ]
    print("after the return, frame: PSNR dB against a clean decode of it / of the stale one:", figures)
    assert len(figures) >= 3, figures
    assert all(decoded >= 30.0 and decoded > old + 6.0 for _, decoded, old in figures), figures
