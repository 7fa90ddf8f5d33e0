"""``teleview demo`` in headless Chromium: the page paints the composite, a key press steers the gimbal,
and with a 1 s display delay the composite answers at once while the delayed view lags by the delay."""

from __future__ import annotations

import http.server
import itertools
import json
import math
import re
import statistics
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from playwright.sync_api import Page, sync_playwright

from teleview.common import keys, messages
from teleview.common.geometry import euler_from_quat
from teleview.harness.browser import CHROMIUM, CHROMIUM_ARGS, normal_priority_for_children
from teleview.harness.demo_rig import DemoRig
from teleview.harness.processes import LOOPBACK, Probe

V = "uav1"
COMPOSITE = f"teleview/{V}/view/composite"
DELAYED = f"teleview/{V}/view/delayed"
ATTITUDE = keys.gimbal_attitude(V)
ONBOARD_HEALTH = keys.health(V, "onboard")
OPERATOR_HEALTH = keys.health(V, "operator")
PRESSES = 6


@pytest.fixture(scope="module")
def delayed_demo() -> Iterator[DemoRig]:
    rig = DemoRig(1.0)
    yield rig
    assert rig.close() == 0


@pytest.fixture(scope="module")
def page(delayed_demo: DemoRig) -> Iterator[Page]:
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        # A context of its own (one browser profile): a page of another site can be opened beside it.
        page = browser.new_context(viewport={"width": 1280, "height": 720}).new_page()
        page.goto(delayed_demo.demo.page_url())
        page.wait_for_function("window.televiewStats.framesPainted > 5", timeout=60_000)
        print("chromium threads set back to normal priority:", normal_priority_for_children("chromium"))
        yield page
        browser.close()


def header(attachment: bytes | None) -> messages.CompositeHeader:
    return messages.decode(attachment or b"", messages.CompositeHeader)


def grey(jpeg: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE).astype(np.float32)


def noise_floor(samples: list[tuple[float, bytes, bytes | None]], ref_jpeg: bytes) -> float:
    """How much frames of a still gimbal differ from the reference (IMU noise, re-rendering, JPEG)."""
    ref = grey(ref_jpeg)
    return max(float(np.mean(np.abs(grey(jpeg) - ref))) for _, jpeg, _ in samples)


@dataclass(frozen=True)
class Answer:
    """When a view first showed a key's effect: its publish time (metadata, ground clock = this host's)
    by yaw and by picture, and when it reached the test's own session."""

    meta_published_ns: int
    image_published_ns: int
    meta_arrived: float
    image_arrived: float


def first_change(
    samples: list[tuple[float, bytes, bytes | None]], ref_jpeg: bytes, ref_yaw: float, floor: float
) -> Answer | None:
    """The first frame whose yaw moved from the reference, and the first whose picture did."""
    ref = grey(ref_jpeg)
    meta: tuple[float, int] | None = None
    image: tuple[float, int] | None = None
    for t, jpeg, att in samples:
        h = header(att)
        if meta is None and abs(h.yaw_deg - ref_yaw) > 0.3:
            meta = (t, h.publish_ns)
        # Well over the noise: three times it, or (a noisy reference, frames still catching up on a loaded
        # machine: a floor of 12 was seen) six grey levels over it.
        if image is None and float(np.mean(np.abs(grey(jpeg) - ref))) > max(4.0, min(3 * floor, floor + 6.0)):
            image = (t, h.publish_ns)
        if meta is not None and image is not None:
            return Answer(meta[1], image[1], meta[0], image[0])
    return None


def wait_still(p: Probe, still_s: float = 1.6) -> None:
    """Until the composite's yaw has held within 0.2° (IMU noise: 0.1°) for ``still_s``: the gimbal has
    stopped and, the display delay (1 s) later, the PTZ frames the composite shows have caught up."""

    def still() -> bool:
        now = time.monotonic()
        recent = p.since(COMPOSITE, now - still_s)
        if not recent or recent[0][0] > now - still_s + 0.1:  # a window that is not yet full
            return False
        yaws = [header(a).yaw_deg for _, _, a in recent]
        return max(yaws) - min(yaws) < 0.2

    p.wait_until(still, 5.0, "the gimbal to stand still")


class Press:
    """One key press on the page and how the views answered it, in ms from when the page handled it."""

    def __init__(self, page: Page, rig: DemoRig, key: str, hold_s: float) -> None:
        p = rig.probe
        p.wait_count(DELAYED, 1, 10)
        _, self.comp_ref, comp_att = p.since(COMPOSITE, 0)[-1]
        _, self.del_ref, del_att = p.since(DELAYED, 0)[-1]
        self.comp_yaw, self.del_yaw = header(comp_att).yaw_deg, header(del_att).yaw_deg
        # The noise floor over the last 0.3 s, not a count of frames: the display loop slows on a busy
        # machine, and a dozen composites then reach back to while the last move's frames came in.
        recent = time.monotonic() - 0.3
        comp_floor = noise_floor(
            (p.since(COMPOSITE, recent)[:-1] or p.since(COMPOSITE, 0)[-3:-1]), self.comp_ref
        )
        del_floor = noise_floor(p.since(DELAYED, 0)[-10:-1], self.del_ref)
        att_ref = messages.decode(p.since(ATTITUDE, 0)[-1][1], messages.AttitudeSample)
        before = page.evaluate("window.televiewStats.lastKeyAtMs")
        self.pressed = pressed = time.monotonic()
        page.keyboard.down(key)

        def gimbal_moved() -> bool:
            recent = p.since(ATTITUDE, pressed)
            q = messages.decode(recent[-1][1], messages.AttitudeSample).q if recent else att_ref.q
            return abs(q[3] - att_ref.q[3]) > 0.005

        p.wait_until(gimbal_moved, 2.0, "the gimbal attitude to change on Zenoh")
        p.wait_until(lambda: time.monotonic() - pressed >= hold_s, hold_s + 1.0, "the key to be held")
        page.keyboard.up(key)
        key_ms = page.evaluate("window.televiewStats.lastKeyAtMs")
        assert key_ms != before, "the page did not handle the key"
        # The key counts from when the page handled it: a browser starved of CPU may take a while to
        # dispatch the synthetic key event, which is not the system's answer time.
        self.key_ns = int(key_ms * 1e6)
        self.key = time.monotonic() - (time.time_ns() - self.key_ns) / 1e9  # the same instant, monotonic
        self.composite = first_change(p.since(COMPOSITE, pressed), self.comp_ref, self.comp_yaw, comp_floor)
        if self.composite is None:
            # Not shown by the time the key was released (a stalled ground, or a picture change still
            # under the noise floor): ten more composites, then look again. The answer's time is its
            # publish stamp, so looking later does not flatter it.
            p.wait_count(COMPOSITE, p.count(COMPOSITE) + 10, 5.0)
            self.composite = first_change(
                p.since(COMPOSITE, pressed), self.comp_ref, self.comp_yaw, comp_floor
            )
        self.delayed = first_change(p.since(DELAYED, pressed), self.del_ref, self.del_yaw, del_floor)
        assert self.composite is not None, (
            f"the composite never showed the key (ref yaw {self.comp_yaw:.2f}, floor {comp_floor:.1f}); "
            "after the press, yaw / picture change: "
            + ", ".join(
                f"{header(a).yaw_deg:.2f}/{float(np.mean(np.abs(grey(j) - grey(self.comp_ref)))):.1f}"
                for _, j, a in p.since(COMPOSITE, pressed)[:40]
            )
        )
        self.stages = self._stages(p, att_ref)

    def _stages(self, p: Probe, att_ref: messages.AttitudeSample) -> str:
        """Where the time went: the gimbal measuring the motion, the ground receiving the attitude it
        predicted from, the composite published (ms from the page's key)."""
        ref_yaw = euler_from_quat(att_ref.q)[0]
        measured = next(
            (
                a.capture_ns
                for a in (
                    messages.decode(b, messages.AttitudeSample) for _, b, _ in p.since(ATTITUDE, self.pressed)
                )
                if abs(math.degrees(euler_from_quat(a.q)[0] - ref_yaw)) > 0.3
            ),
            None,
        )
        assert self.composite is not None
        h = next(
            header(att)
            for _, _, att in p.since(COMPOSITE, self.pressed)
            if header(att).publish_ns == self.composite.meta_published_ns
        )
        return "/".join(
            "-" if ns is None else str(round((ns - self.key_ns) / 1e6))
            for ns in (measured, h.attitude_arrival_ns, h.publish_ns)
        )

    def ms(self, answer: Answer) -> tuple[float, float]:
        return (
            (answer.meta_published_ns - self.key_ns) / 1e6,
            (answer.image_published_ns - self.key_ns) / 1e6,
        )


def test_page_paints_and_a_key_steers_with_prediction(page: Page, delayed_demo: DemoRig) -> None:
    p = delayed_demo.probe
    n0, t0 = page.evaluate("window.televiewStats.framesPainted"), time.monotonic()
    p.wait_until(lambda: time.monotonic() - t0 >= 2.0, 5.0, "two seconds of painting")
    fps = (page.evaluate("window.televiewStats.framesPainted") - n0) / (time.monotonic() - t0)
    # How many frames a second the page paints is the machine's (``teleview bench demo``); here: they
    # flow, and the page only ever moves on to a newer composite.
    assert fps >= 3, f"{fps:.1f} frames/s painted"
    seqs = [p["seq"] for p in page.evaluate("window.televiewStats.paints") if p["view"] == "composite"]
    assert len(seqs) >= 5 and all(b > a for a, b in itertools.pairwise(seqs)), seqs[-20:]
    stats = page.evaluate("window.televiewStats")
    assert stats["predicting"] is True and stats["lastContentAgeMs"] >= 1000  # the display delay holds frames
    # Chromium without WebGL (--disable-3d-apis): the page is on the server path, and says why.
    assert stats["path"] == "server" and "WebGL2" in stats["pathReason"], stats["pathReason"]
    # One long press, held until the delayed view has shown it too.
    first = Press(page, delayed_demo, "ArrowRight", 1.6)
    assert page.evaluate("window.televiewStats.controlHeld") is True
    assert first.composite is not None and first.delayed is not None, "the delayed view never moved"
    comp_meta, comp_image = first.ms(first.composite)
    del_meta, del_image = first.ms(first.delayed)
    arrived = (first.composite.meta_arrived - first.key) * 1000
    print(
        f"key to view, ms: composite {comp_meta:.0f} (metadata) {comp_image:.0f} (picture), reached the "
        f"test's session at {arrived:.0f}; delayed {del_meta:.0f} / {del_image:.0f}; painted {fps:.1f}/s"
    )
    assert del_meta >= 1000 and del_image >= 1000, (del_meta, del_image)
    assert del_meta < 1800 and del_image < 1800, (del_meta, del_image)
    # Short presses to either side. How soon the composite shows a press is the machine's figure (issue 4
    # asks for 150 ms; ``teleview bench`` measures it): everything here (four services, Chromium, this
    # test) shares two cores, and a press can meet a scheduler stall anywhere along the path (the stages
    # printed show where). What the test holds is the mechanism: the composite answers without waiting
    # for the delayed frames, well inside the 1 s display delay, every press.
    answers, stages = [max(comp_meta, comp_image)], [first.stages]
    for i in range(PRESSES - 1):
        wait_still(p)
        press = Press(page, delayed_demo, "ArrowLeft" if i % 2 == 0 else "ArrowRight", 0.3)
        assert press.composite is not None
        answers.append(max(press.ms(press.composite)))
        stages.append(press.stages)
    print("key to composite, ms, each press:", [round(a) for a in answers])
    print("  stages (gimbal measured 0.3° / ground got the attitude / published):", stages)
    assert statistics.median(answers) <= 300, answers
    assert max(answers) <= 700, answers


def test_p_toggles_to_the_delayed_view(page: Page) -> None:
    page.keyboard.press("p")
    page.wait_for_function(
        "!window.televiewStats.predicting && window.televiewStats.lastView === 'delayed'", timeout=10_000
    )
    page.keyboard.press("p")
    page.wait_for_function(
        "window.televiewStats.predicting && window.televiewStats.lastView === 'composite'", timeout=10_000
    )


def test_a_second_viewer_watches_and_is_told_who_has_control(page: Page, delayed_demo: DemoRig) -> None:
    page.keyboard.press("ArrowRight")  # the first page takes control
    page.wait_for_function("window.televiewStats.controlHeld", timeout=10_000)
    other = page.context.browser.new_page()  # type: ignore[union-attr]
    try:
        other.goto(delayed_demo.demo.page_url())
        other.wait_for_function("window.televiewStats.framesPainted > 5", timeout=30_000)
        other.keyboard.down("ArrowLeft")
        other.wait_for_function(
            "document.getElementById('control').textContent.includes('has control')", timeout=10_000
        )
        other.keyboard.up("ArrowLeft")
        text = other.evaluate("document.getElementById('control').textContent")
        assert text.startswith("pilot-") and "has control" in text
        assert other.evaluate("window.televiewStats.controlHeld") is False
    finally:
        other.close()


def test_the_hud_shows_each_streams_coded_quality(page: Page) -> None:
    """The HUD says each H.264 stream's QP, its encoder's PSNR and its bits per pixel, as the ground got
    them: a starved stream shows there."""
    page.wait_for_function("document.getElementById('hud').textContent.includes('omni QP')", timeout=30_000)
    text = page.evaluate("document.getElementById('hud').textContent")
    for camera in ("ptz", "omni"):
        assert re.search(rf"{camera} QP \d+ [\d.]+ dB [\d.]+ bpp", text), text


def _commands_taken(health: messages.Health) -> dict[str, float | int | str]:
    """What the onboard service counts of the commands it got: accepted by mode, and refused by reason."""
    return {k: v for k, v in health.commands.items() if k.startswith(("accepted_", "rejected_"))}


def _holds_still(rig: DemoRig, before: tuple[float, dict[str, float | int | str]]) -> None:
    """In the onboard health of a second from now (whatever was sent has arrived by then): the counters
    as they were ``before``, and the gimbal where it was."""
    yaw, taken = before
    later = rig.health(ONBOARD_HEALTH, time.monotonic() + 1.0)
    assert _commands_taken(later) == taken, (taken, _commands_taken(later))
    assert abs(rig.yaw() - yaw) < 0.05, (yaw, rig.yaw())


def test_a_viewers_page_cannot_steer_zoom_or_take_control(page: Page, delayed_demo: DemoRig) -> None:
    """The viewer's URL: the page watches, and what a tampered one sends (inputs, zoom, a study start, a
    release) is refused and counted; the gimbal and the onboard counters do not move."""
    viewer = page.context.browser.new_page()  # type: ignore[union-attr]  # a browser with no pilot cookie
    try:
        viewer.goto(delayed_demo.demo.page_url("viewer"))
        viewer.wait_for_function("window.televiewStats.framesPainted > 3", timeout=30_000)
        assert viewer.evaluate("window.televiewStats.role") == "viewer"
        assert "watching only" in viewer.inner_text("#control")
        start = time.monotonic()
        before = (delayed_demo.yaw(), _commands_taken(delayed_demo.health(ONBOARD_HEALTH, start)))
        viewer.keyboard.down("ArrowRight")
        viewer.keyboard.press("+")
        tampered = [
            {"type": "input", "yaw": 1, "pitch": 0},
            {"type": "input", "yaw": 0, "pitch": 0, "zoom": 1},
            {"type": "release"},
            {"type": "study-start", "task": "tracking"},
        ]
        for msg in tampered:  # the page's own socket, as a page with its script changed would use it
            send = f"window.televiewSocket.send({json.dumps(json.dumps(msg))})"
            viewer.evaluate(f"for (let i = 0; i < 10; i++) {send}")
        viewer.wait_for_function("(window.televiewStats.lastError || '').includes('viewer')", timeout=10_000)
        refused = delayed_demo.health(OPERATOR_HEALTH, time.monotonic()).commands
        viewer.keyboard.up("ArrowRight")
        assert int(refused.get("refused_viewer", 0)) >= 40, refused
        _holds_still(delayed_demo, before)
        assert viewer.evaluate("window.televiewStats.controlHeld") is False
    finally:
        viewer.close()


ATTACKER_PAGE = """<!doctype html><title>another site</title><script>
window.result = "pending";
const ws = new WebSocket("ws://127.0.0.1:%d/ws");
ws.onopen = () => { window.result = "open";
  setInterval(() => ws.send(JSON.stringify({ type: "input", yaw: 1, pitch: 0 })), 50); };
ws.onclose = (e) => { if (window.result === "pending") window.result = "refused " + e.code; };
</script>"""


def test_a_page_of_another_origin_with_the_pilots_cookie_cannot_open_the_socket(
    page: Page, delayed_demo: DemoRig
) -> None:
    """A page served from another port of this host, in the browser that holds the pilot's cookie (the
    same site: SameSite lets the cookie ride along), opens the operator's WebSocket: 403, nothing moves."""

    class Attacker(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = (ATTACKER_PAGE % delayed_demo.http).encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *_args: object) -> None:
            pass  # the test's output stays the services'

    server = http.server.ThreadingHTTPServer((LOOPBACK, 0), Attacker)
    serving = threading.Thread(target=server.serve_forever, daemon=True)
    serving.start()
    attack = page.context.new_page()  # the pilot's browser: its cookie is there
    try:
        start = time.monotonic()
        before = (delayed_demo.yaw(), _commands_taken(delayed_demo.health(ONBOARD_HEALTH, start)))
        counted = delayed_demo.health(OPERATOR_HEALTH, start).commands
        attack.goto(f"http://{LOOPBACK}:{server.server_port}/")
        attack.wait_for_function("window.result !== 'pending'", timeout=10_000)
        assert attack.evaluate("window.result").startswith("refused"), attack.evaluate("window.result")
        after = delayed_demo.health(OPERATOR_HEALTH, time.monotonic()).commands
        # Refused by its origin, not for want of the cookie: the browser did send it.
        assert int(after.get("refused_origin", 0)) == int(counted.get("refused_origin", 0)) + 1, after
        assert after.get("refused_unauthorized", 0) == counted.get("refused_unauthorized", 0), after
        _holds_still(delayed_demo, before)
    finally:
        attack.close()
        server.shutdown()
        server.server_close()
