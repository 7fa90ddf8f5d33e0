"""The page's compositor (``static/compose.js``, WebGL2 in headless Chromium on SwiftShader) against the
ground's Python compositor, pixel for pixel: the same PTZ and omni pictures and rotations as every case of
``teleview eval prediction``, at 1280x720, read back from the canvas with ``readPixels``."""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from importlib import resources
from typing import Any

import cv2
import numpy as np
import pytest

from teleview.common.rig import RigConfig
from teleview.ground.compositor import Compositor
from teleview.ground.compositor.page_view import page_view
from teleview.ground.eval_prediction import PredictionCase, case_frames, standard_cases, translation_cases
from teleview.ground.predict import InspectionPlane
from teleview.harness.browser import CHROMIUM, WEBGL_ARGS
from teleview.sim.world import default_world

SIZE = (1280, 720)
MIN_PSNR_DB = 35.0
ORIGIN = "http://127.0.0.1:9"  # never reached: the test's route answers every request
STATIC = resources.files("teleview.operator").joinpath("static")
TEST_PAGE = """<!doctype html><canvas id="c" width="1280" height="720"></canvas><script type="module">
import { PageCompositor } from "./compose.js";
const compositor = new PageCompositor(document.getElementById("c"));
async function picture(name) {
  const blob = await (await fetch(name)).blob();
  return createImageBitmap(blob, { premultiplyAlpha: "none", colorSpaceConversion: "none" });
}
window.load = async (camera, name) => {
  const bitmap = await picture(name);
  compositor.upload(camera, bitmap, bitmap.width, bitmap.height);
  bitmap.close();
};
window.render = (view) => {
  compositor.draw(view);
  const pixels = compositor.read();
  let text = "";
  for (let i = 0; i < pixels.length; i += 0x8000)
    text += String.fromCharCode(...pixels.subarray(i, i + 0x8000));
  return btoa(text);
};
window.drawOnly = (view) => compositor.draw(view);
window.compositorForTest = compositor;
window.ready = true;
</script>"""


def _cases(
    cases: list[PredictionCase] | None = None,
) -> Iterator[tuple[str, np.ndarray, np.ndarray, np.ndarray, dict[str, object]]]:
    """Each case's name, PTZ and omni pictures, the Python composite and the view as the page takes it;
    a moving vehicle's view moved through the plane it drifts past."""
    rig = RigConfig()
    for case, run, _truth, ptz, omni in case_frames(
        rig=rig, world=default_world(), cases=cases or standard_cases(), size=SIZE, progress=False
    ):
        compositor = Compositor(
            rig, plane=None if case.plane_m is None else InspectionPlane(distance_m=case.plane_m)
        )
        motion = None
        if case.speed_m_s > 0:
            motion, _ = run.positions.motion(
                ptz_capture_ns=run.capture_ns,
                omni_capture_ns=run.capture_ns,
                display_ns=run.display_ns,
                plane=compositor.plane,
                now_ns=run.display_ns,
            )
            assert motion is not None
        args: dict[str, Any] = {"ptz": ptz, "omni": omni, "gimbal": run.history, "display_ns": run.display_ns}
        args |= {"size": SIZE, "motion": motion, "zoom_mm": case.focal_display_mm}
        out = compositor.compose(mode="predictive", **args)
        view = compositor.view(**args)
        page = page_view(
            view,
            compositor.omni_at(omni.image.shape[1]),
            plane=compositor.plane,
            gain_bgr=compositor.gain,
            feather_px=compositor.feather_px,
        )
        name = f"{case.case} {case.delay_s:.1f} s {case.rate_deg_s:.0f} deg/s"
        if case.speed_m_s > 0:
            name += f" {case.speed_m_s:g} m/s, plane {case.plane_m:g} m"
        yield name, ptz.image, omni.image, out.image, page


@pytest.fixture(scope="module")
def page() -> Iterator[object]:
    from playwright.sync_api import Route, sync_playwright  # noqa: PLC0415 - the browser tests only

    pictures: dict[str, bytes] = {}

    def answer(route: Route) -> None:
        name = route.request.url.removeprefix(ORIGIN + "/")
        if name == "test.html":
            route.fulfill(body=TEST_PAGE, content_type="text/html")
        elif name.endswith(".js"):
            route.fulfill(body=STATIC.joinpath(name).read_text(), content_type="text/javascript")
        else:
            route.fulfill(body=pictures[name], content_type="image/png")

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=WEBGL_ARGS)
        try:
            tab = browser.new_page()
            tab.route(f"{ORIGIN}/**", answer)
            tab.goto(f"{ORIGIN}/test.html")
            tab.wait_for_function("window.ready === true", timeout=30_000)
            tab.pictures = pictures  # type: ignore[attr-defined]
            yield tab
        finally:
            browser.close()


def _render(page: object, ptz: np.ndarray, omni: np.ndarray, view: dict[str, object]) -> np.ndarray:
    pictures: dict[str, bytes] = page.pictures  # type: ignore[attr-defined]
    for camera, image in (("ptz", ptz), ("omni", omni)):
        name = f"{camera}-{len(pictures)}.png"
        pictures[name] = cv2.imencode(".png", image)[1].tobytes()
        page.evaluate(f"window.load({json.dumps(camera)}, {json.dumps(name)})")  # type: ignore[attr-defined]
    rgba = base64.b64decode(page.evaluate("(view) => window.render(view)", view))  # type: ignore[attr-defined]
    pixels = np.frombuffer(rgba, np.uint8).reshape(SIZE[1], SIZE[0], 4)
    return np.ascontiguousarray(pixels[..., 2::-1])  # RGBA to BGR


def test_the_page_composes_every_prediction_case_as_the_ground_does(page: object) -> None:
    scores = {}
    for name, ptz, omni, python, view in _cases():
        scores[name] = float(cv2.PSNR(_render(page, ptz, omni, view), python))
    print("page against Python, PSNR dB:", json.dumps({k: round(v, 2) for k, v in scores.items()}))
    assert len(scores) == len(standard_cases())
    worst = min(scores, key=scores.__getitem__)
    assert scores[worst] >= MIN_PSNR_DB, (worst, scores)


def test_the_page_moves_the_view_through_the_plane_as_the_ground_does(page: object) -> None:
    """Issue 31's drift, approach and pan with drift, the plane at 3 and 6 m: the page's warp through
    the plane and its omni cast from the moved centres, against the ground's; and a page that only
    turned the view would be far from it."""
    moving = [c for c in translation_cases() if c.depth_error is None]
    scores, turned = {}, {}
    for name, ptz, omni, python, view in _cases(moving):
        scores[name] = float(cv2.PSNR(_render(page, ptz, omni, view), python))
        if name.startswith("drift"):
            turned[name] = float(cv2.PSNR(_render(page, ptz, omni, {**view, "moved": None}), python))
    print("page against Python, moving, PSNR dB:", json.dumps({k: round(v, 2) for k, v in scores.items()}))
    assert len(scores) == len(moving)
    worst = min(scores, key=scores.__getitem__)
    assert scores[worst] >= MIN_PSNR_DB, (worst, scores)
    assert max(turned.values()) < MIN_PSNR_DB - 10, turned


def test_the_delayed_view_is_the_ptz_picture_and_a_wrong_picture_shows(page: object) -> None:
    """``P``'s view is the picture itself, scaled to the canvas as the ground's ``delayed`` mode scales it;
    and the comparison above can fail: a view from another case's rotation is far below the bar."""
    cases = _cases()
    _, ptz, omni, python, view = next(cases)
    delayed = _render(page, ptz, omni, {**view, "mode": "delayed"})
    scaled = cv2.resize(ptz, SIZE, interpolation=cv2.INTER_AREA)  # the ground's delayed mode
    print("delayed view against the ground's, PSNR dB:", round(float(cv2.PSNR(delayed, scaled)), 2))
    assert float(cv2.PSNR(delayed, scaled)) >= MIN_PSNR_DB
    _, _, _, _, other = next(cases)
    assert float(cv2.PSNR(_render(page, ptz, omni, other), python)) < MIN_PSNR_DB - 10
