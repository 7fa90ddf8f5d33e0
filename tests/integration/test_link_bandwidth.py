"""A 1 MB/s radio (the ``wifi-bad`` profile: 80±40 ms, 1 MB/s each way) between the drone and the ground:
the onboard service fits JPEG quality, size and rate to the ground's reports, so over 60 s the frame age
stays within the link's latency + two frame intervals (p95) and attitude within the latency + 20 ms."""

from __future__ import annotations

import statistics
import time

import pytest

from teleview.common import keys, messages
from teleview.common.netem import PROFILES, ToxiproxyServer
from teleview.common.testing import Probe, onboard_and_ground

V = "uav1"
HEALTH = keys.health(V, "ground")
SETTLE_S = 30.0  # the controller finds the link's rate from a conservative start
MEASURE_S = 60.0
WINDOW_S = 30.0  # the ground's health carries each stream's p95 age over the last 30 s


def last_with_video(probe: Probe, since: float) -> dict[str, dict[str, float | int | str]]:
    """The newest ground health (from ``since`` on) that reports PTZ and attitude: at 1-2 fps a second
    can pass without a PTZ frame, and a health report lists only the streams that arrived in its second."""
    reports = [messages.decode(b, messages.Health).cameras for _, b, _ in probe.since(HEALTH, since)]
    with_video = [r for r in reports if "ptz" in r and "attitude" in r]
    assert with_video, f"no PTZ frame reached the ground in 5 s: {reports[-3:]}"
    return with_video[-1]


def run(toxiproxy: ToxiproxyServer, measure_s: float) -> None:
    link_profile = PROFILES["wifi-bad"]
    worst_latency_ms = link_profile.latency_ms + link_profile.jitter_ms  # one way, at the jitter's top
    # PTZ 30, omni 15 fps: the onboard service's defaults.
    with onboard_and_ground(toxiproxy, "radio-1mbs", link_profile) as cell:
        probe = Probe([cell.ground_endpoint])
        try:
            probe.watch(HEALTH)
            started = time.monotonic()
            probe.wait_until(
                lambda: time.monotonic() - started >= SETTLE_S, SETTLE_S + 5, "the controller to settle"
            )
            measured_from = time.monotonic()
            windows: list[dict[str, dict[str, float | int | str]]] = []
            while len(windows) < measure_s / WINDOW_S:
                due = measured_from + WINDOW_S * (len(windows) + 1)
                probe.wait_until(
                    lambda due=due: time.monotonic() >= due, WINDOW_S + 5, "the next 30 s window"
                )
                windows.append(last_with_video(probe, due - 5))
            fps = [
                float(messages.decode(b, messages.Health).cameras.get("ptz", {}).get("fps", 0))
                for _, b, _ in probe.since(HEALTH, measured_from)
            ]
        finally:
            probe.close()
    ptz_fps = statistics.median(fps)
    assert ptz_fps >= 1.0, f"video starved: {fps}"
    interval_ms = 1000 / ptz_fps
    levels = [line for line in cell.onboard.lines if "link level" in line]
    print(
        f"1 MB/s, {worst_latency_ms:.0f} ms worst one-way latency: PTZ at {ptz_fps:.1f} fps; "
        f"p95 age per 30 s, ms: ptz {[w['ptz']['age_p95_ms_30s'] for w in windows]}, omni "
        f"{[w.get('omni', {}).get('age_p95_ms_30s') for w in windows]}, attitude "
        f"{[w['attitude']['age_p95_ms_30s'] for w in windows]}; {len(levels)} level changes: "
        + "; ".join(line.split("teleview.onboard: ")[-1] for line in levels)
    )
    for w in windows:
        assert float(w["ptz"]["age_p95_ms_30s"]) <= worst_latency_ms + 2 * interval_ms, w
        assert float(w["attitude"]["age_p95_ms_30s"]) <= worst_latency_ms + 20, w


def test_video_fits_a_1_mb_s_link(toxiproxy: ToxiproxyServer) -> None:
    run(toxiproxy, MEASURE_S)


@pytest.mark.slow
def test_video_fits_a_1_mb_s_link_for_ten_minutes(toxiproxy: ToxiproxyServer) -> None:
    run(toxiproxy, 600.0)
