"""The page path, live: ``teleview demo`` and its page in headless Chromium with WebGL2 (SwiftShader). The
page composes from the vehicle's H.264 while the ground composes nothing; its composite agrees with the
ground's for a still gimbal; a key turns it at the next refresh; a stalled page resumes at the newest
picture; a malformed unit from the vehicle is counted and the page goes on; ``?compose=server`` is the
ground's view."""

from __future__ import annotations

import base64
import time
from collections.abc import Iterator

import cv2
import numpy as np
import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from teleview.common import keys, messages
from teleview.harness.browser import CHROMIUM, WEBGL_ARGS, normal_priority_for_children
from teleview.harness.demo_rig import DemoRig
from teleview.harness.processes import LOOPBACK, Probe

V = "uav1"
GROUND_HEALTH = keys.health(V, "ground")
VIEWPORT = {"width": 640, "height": 360}  # the demo's composite size: the two views side by side


@pytest.fixture(scope="module")
def demo() -> Iterator[DemoRig]:
    rig = DemoRig(0.0, views=False)
    rig.probe.watch(GROUND_HEALTH)
    yield rig
    assert rig.close() == 0


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_playwright() as pw:
        launched = pw.chromium.launch(executable_path=CHROMIUM, args=WEBGL_ARGS)
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def page(demo: DemoRig, browser: Browser) -> Page:
    tab = browser.new_context(viewport=VIEWPORT).new_page()
    tab.goto(demo.demo.page_url())
    tab.wait_for_function("window.televiewStats.framesPainted > 10", timeout=90_000)
    normal_priority_for_children("chromium")
    return tab


def _stats(page: Page) -> dict:
    return dict(page.evaluate("({...window.televiewStats, video: window.televiewPagePath.stats()})"))


def _ground(demo: DemoRig, counter: str) -> int:
    """The ground's composites ``published`` so far, or its ``gains_measured`` without one."""
    return int(demo.health(GROUND_HEALTH, time.monotonic()).commands[counter])


def test_the_page_composes_from_the_video_and_the_ground_composes_nothing(page: Page, demo: DemoRig) -> None:
    stats = _stats(page)
    assert stats["path"] == "page" and stats["pathReason"] is None, stats["pathReason"]
    assert stats["video"]["streams"]["ptz"]["codec"].startswith("avc1.")
    published, gains, painted = (
        _ground(demo, "published"),
        _ground(demo, "gains_measured"),
        stats["framesPainted"],
    )
    page.wait_for_timeout(3000)
    after = _stats(page)
    assert after["framesPainted"] - painted >= 10, after["framesPainted"]
    assert _ground(demo, "published") - published <= 2, (
        "the ground composed while only a composing page watched"
    )
    # (The ground makes a picture of each stream about once a second while only pages compose.)
    assert _ground(demo, "gains_measured") - gains >= 2, "the pages were not told the omni's exposure gain"
    assert after["video"]["malformed"] == 0
    hud = page.inner_text("#hud")  # what the server path's HUD says, from the page's own view and units
    assert "composed here (WebGL2)" in hud and "pitch" in hud and "omni" in hud, hud
    assert "ptz QP" in hud and "omni QP" in hud and " bpp" in hud, hud


def test_its_composite_agrees_with_the_grounds_for_a_still_gimbal(page: Page, demo: DemoRig) -> None:
    watcher = Probe([f"tcp/{LOOPBACK}:{demo.zenoh + 1}"])  # the ground's composites, as a viewer would
    composite = keys.view(V, "composite")
    watcher.watch(composite)
    try:
        watcher.wait_count(composite, 10, 30)
        page.wait_for_timeout(3000)  # the composites of the pictures on their way to the page meanwhile
        scores = []
        for _ in range(12):  # the page's picture held, drawn at the attitude the ground's of it was made for
            page.evaluate("window.televiewPagePath.hold(true)")
            try:
                shown = page.evaluate("window.televiewPagePath.shown.ptz.frame_seq")
                found = _composite_of(watcher, shown)
                if found is None:
                    continue  # the ground skipped the frame the page shows: another try
                jpeg, attachment = found
                q = list(_header(attachment).q_display or ())
                shot = page.evaluate("(q) => window.televiewPagePath.snapshot(q)", q)
            finally:
                page.evaluate("window.televiewPagePath.hold(false)")
            if shot is None or shot["seq"] != shown:
                continue  # the hold came a picture late: another try
            if shot["omniSeq"] != _header(attachment).omni_seq:
                continue  # the ground's view of that PTZ frame had another omni picture: another try
            rgba = np.frombuffer(base64.b64decode(shot["rgba"]), np.uint8)
            mine = np.ascontiguousarray(rgba.reshape(shot["height"], shot["width"], 4)[..., 2::-1])
            ground = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            assert ground.shape == mine.shape, (ground.shape, mine.shape)
            scores.append(float(cv2.PSNR(mine, ground)))
            if len(scores) == 5:
                break
            page.wait_for_timeout(300)
        print("page against ground, live, PSNR dB:", [round(s, 2) for s in scores])
        assert len(scores) >= 3 and min(scores) >= 30.0, scores
    finally:
        watcher.close()


def _composite_of(watcher: Probe, seq: int) -> tuple[bytes, bytes | None] | None:
    """A ground composite of PTZ frame ``seq``, or None once the ground has composed a later frame without it
    (a ground on a busy machine skips a frame the page shows)."""

    def views() -> list[tuple[int, bytes, bytes | None]]:
        return [(_header(a).ptz_seq, p, a) for _, p, a in watcher.since(keys.view(V, "composite"), 0.0)]

    def settled() -> bool:
        return any(s >= seq for s, _, _ in views())

    watcher.wait_until(settled, 10, f"a ground composite of PTZ frame {seq} or a later one")
    of_it = [(p, a) for s, p, a in views() if s == seq]
    return of_it[-1] if of_it else None


def _header(attachment: bytes | None) -> messages.CompositeHeader:
    return messages.decode(attachment or b"", messages.CompositeHeader)


def test_a_key_turns_the_view_at_the_next_refresh(page: Page, demo: DemoRig) -> None:
    # From the key on (by time: the page keeps its newest 600 paints, so a count would stand still).
    since_ns = page.evaluate("Date.now() * 1e6")
    after = f"window.televiewStats.paints.filter((p) => p.paintNs >= {since_ns})"
    page.keyboard.down("ArrowRight")
    try:
        page.wait_for_function(f"{after}.some((p) => p.follows !== 'none')", timeout=10_000)
        paints = page.evaluate(after)
        moved = next(i for i, p in enumerate(paints) if p["follows"] != "none")
        assert paints[moved]["follows"] == "stick"  # the page's own, before the ground heard it
        yaw0 = demo.yaw()
        demo.probe.wait_until(lambda: abs(demo.yaw() - yaw0) > 1.0, 10, "the gimbal turning")
    finally:
        page.keyboard.up("ArrowRight")
    assert page.evaluate("window.televiewStats.controlHeld") is True


def test_a_stalled_page_resumes_at_the_newest_picture(page: Page) -> None:
    page.evaluate("(() => { const end = performance.now() + 2000; while (performance.now() < end); })()")
    resumed = time.monotonic()
    page.wait_for_function("window.televiewStats.lastContentAgeMs < 600", timeout=10_000)
    assert time.monotonic() - resumed < 5.0
    painted = page.evaluate("window.televiewStats.framesPainted")
    page.wait_for_function(f"window.televiewStats.framesPainted > {painted + 10}", timeout=10_000)


def test_a_malformed_unit_from_the_vehicle_is_counted_and_the_page_goes_on(page: Page, demo: DemoRig) -> None:
    ptz = _stats(page)["video"]["streams"]["ptz"]
    junk = b"\x00\x00\x00\x01\x67" + bytes(range(256)) * 8  # a parameter set that is not one
    header = messages.FrameHeader(
        camera="ptz",
        capture_ns=time.time_ns(),
        publish_ns=time.time_ns(),
        width=1920,
        height=1080,
        codec="h264",
        keyframe=True,
        seq=10**9,
    )
    demo.probe.put(keys.camera(V, "ptz", "h264"), junk, attachment=messages.encode(header))
    page.wait_for_function(
        f"window.televiewPagePath.stats().streams.ptz.units > {ptz['units'] + 30}", timeout=20_000
    )
    after = _stats(page)["video"]["streams"]["ptz"]
    assert after["errors"] + after["gaps"] > ptz["errors"] + ptz["gaps"], (ptz, after)
    decoded = after["decoded"]
    page.wait_for_function(
        f"window.televiewPagePath.stats().streams.ptz.decoded > {decoded + 5}", timeout=20_000
    )
    assert _stats(page)["path"] == "page"


#: Drops the next ``lost`` PTZ units after a keyframe on their way into the page (a unit lost between the
#: vehicle and the page), and notes their numbers in ``window.televiewLost`` and when in ``televiewLostAt``.
LOSE_UNITS = """(lost) => {
  const path = window.televiewPagePath, take = path.message.bind(path), numbers = [];
  let afterKeyframe = false;
  window.televiewLost = numbers;
  path.message = (data) => {
    const length = new DataView(data).getUint32(0);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(data, 4, length)));
    if (header.camera === "ptz") {
      if (header.keyframe) afterKeyframe = true;
      else if (afterKeyframe && numbers.length < lost) {
        numbers.push(header.seq);
        window.televiewLostAt = performance.timeOrigin + performance.now();
        return;
      }
    }
    take(data);
  };
}"""


def test_a_lost_unit_stops_decoding_until_the_keyframe_the_page_asks_for(page: Page) -> None:
    """A delta decoded without its reference would be a corrupt picture: after a unit lost on its way, the
    page decodes nothing until a keyframe, asks for one, and shows it soon after it comes."""
    before = _stats(page)["video"]["streams"]["ptz"]
    page.evaluate(LOSE_UNITS, 2)
    page.wait_for_function("window.televiewLost.length === 2", timeout=20_000)
    lost, lost_at = page.evaluate("[window.televiewLost, window.televiewLostAt]")
    page.wait_for_function(
        f"window.televiewPagePath.stats().streams.ptz.keyframes.some((k) => k.atMs > {lost_at})",
        timeout=10_000,
    )
    keyframe = next(k for k in _stats(page)["video"]["streams"]["ptz"]["keyframes"] if k["atMs"] > lost_at)
    page.wait_for_function(
        f"window.televiewStats.paints.some((p) => p.seq >= {keyframe['seq']})", timeout=5_000
    )
    resumed = next(p for p in page.evaluate("window.televiewStats.paints") if p["seq"] >= keyframe["seq"])
    stats = _stats(page)["video"]
    after = stats["streams"]["ptz"]
    resume_ms = resumed["paintNs"] / 1e6 - keyframe["atMs"]
    print(
        f"lost {lost}, the next keyframe {keyframe['seq']}, painted {resume_ms:.0f} ms after it came; {after}"
    )
    decoded = [s for s in stats["decodedSeqs"]["ptz"] if lost[-1] < s < keyframe["seq"]]
    assert not decoded, f"pictures decoded without their reference: {decoded}"
    assert after["gaps"] > before["gaps"] and after["dropped"] > before["dropped"], (before, after)
    assert keyframe["seq"] - lost[-1] < 25, "no keyframe asked for: the stream's own came first"
    assert resume_ms <= 1000.0


def test_compose_server_in_the_url_shows_the_grounds_view(demo: DemoRig, browser: Browser) -> None:
    tab = browser.new_context(viewport=VIEWPORT).new_page()
    try:
        tab.goto(demo.demo.page_url() + "&compose=server")
        tab.wait_for_function("window.televiewStats.framesPainted > 3", timeout=60_000)
        stats = tab.evaluate("window.televiewStats")
        assert stats["path"] == "server" and "compose=server" in stats["pathReason"], stats["pathReason"]
        assert stats["paints"][-1]["view"] == "composite" and "relayMs" in stats["paints"][-1]
        # The ground made a picture only once a second while pages alone composed; watched again, it shows
        # the newest at once.
        tab.wait_for_function("window.televiewStats.lastContentAgeMs < 500", timeout=10_000)
    finally:
        tab.close()
