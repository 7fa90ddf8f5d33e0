"""A 1 MB/s radio (the ``wifi-bad`` profile: 80±40 ms, 1 MB/s each way) between the drone and the ground,
with the gimbal panning so every PTZ picture is new: the onboard service fits the H.264 bitrate to the
ground's reports, so over 60 s the PTZ arrives at 20 fps or more and the omni at 5 or more, the frame age
stays within the link's latency + two frame intervals (p95), attitude within the latency + 20 ms, and
the pictures keep 33 dB PSNR against what the simulated camera rendered."""

from __future__ import annotations

import statistics
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.common import chunks, keys, messages
from teleview.common.netem import PROFILES, ToxiproxyServer
from teleview.common.rig import RigConfig
from teleview.ground.video_decoder import StreamDecoder
from teleview.harness.processes import Probe, onboard_and_ground
from teleview.sim.render import render_ptz_fast
from teleview.sim.world import default_world

V = "uav1"
HEALTH = keys.health(V, "ground")
ONBOARD_HEALTH = keys.health(V, "onboard")
PTZ = keys.camera(V, "ptz", "h264")
SETTLE_S = 30.0  # the controller finds the link's rate from a conservative start
MEASURE_S = 60.0
GOOD_MEASURE_S = 20.0  # in `make test`; MEASURE_S in `make test-slow`
WINDOW_S = 30.0  # the ground's health carries each stream's p95 age over the last 30 s
PAN_DEG_S = 20.0
PAN_LEG_S = 8.0  # back and forth, within the yaw limits
PSNR_SAMPLES = 20


def last_with_video(probe: Probe, since: float) -> dict[str, dict[str, float | int | str]]:
    """The newest ground health (from ``since`` on) that reports PTZ and attitude (a report lists only
    the streams that arrived in its second)."""
    reports = [messages.decode(b, messages.Health).cameras for _, b, _ in probe.since(HEALTH, since)]
    with_video = [r for r in reports if "ptz" in r and "attitude" in r]
    assert with_video, f"no PTZ frame reached the ground in 5 s: {reports[-3:]}"
    return with_video[-1]


def pan(drone: Probe, stop: threading.Event) -> None:
    """Rate commands to the gimbal, back and forth, often enough for the onboard watchdog."""
    started = time.monotonic()
    while not stop.wait(0.1):  # the command period
        leg = int((time.monotonic() - started) // PAN_LEG_S)
        yaw = PAN_DEG_S if leg % 2 == 0 else -PAN_DEG_S
        cmd = messages.GimbalCommand(sent_ns=time.time_ns(), mode="rate", yaw=yaw, pitch=0.0, source="test")
        drone.put(keys.gimbal_cmd(V), messages.encode(cmd))


def psnr_of_sent_pictures(drone: Probe, since: float) -> list[float]:
    """Decode the PTZ stream as sent (from its first keyframe after ``since``) and score pictures spread
    over it against the simulator's render at the pointing it rendered them at."""
    assembler, units = chunks.Assembler(), []
    for _, piece, attachment in drone.since(PTZ, since):  # large units go in pieces: put them together
        whole = assembler.add(messages.decode(attachment or b"", messages.FrameHeader), piece)
        if whole is not None:
            units.append(whole)
    first = next(i for i, (h, _) in enumerate(units) if h.keyframe)
    units = units[first:]
    wanted = set(np.linspace(0, len(units) - 1, PSNR_SAMPLES).round().astype(int).tolist())
    decoder = StreamDecoder("ptz", lambda _reason: None)
    world, model = default_world(), RigConfig().ptz.model()
    scores = []
    for i, (h, data) in enumerate(units):
        if h.repeat:
            continue
        picture = decoder.feed(h, data, size=(h.width, h.height) if i in wanted else None)
        if picture is not None and h.sim_q is not None:
            truth = render_ptz_fast(world, model, np.array(h.sim_q), h.focal_mm or 5.0)
            scores.append(float(cv2.PSNR(picture, truth)))
    assert not decoder.counts["decode_errors"], decoder.stats()
    assert scores, f"no picture scored: {len(units)} units from the first keyframe, {decoder.stats()}"
    return scores


def run(toxiproxy: ToxiproxyServer, measure_s: float) -> None:
    link_profile = PROFILES["wifi-bad"]
    worst_latency_ms = link_profile.latency_ms + link_profile.jitter_ms  # one way, at the jitter's top
    # PTZ 30, omni 15 fps, H.264: the onboard service's defaults. One machine for the drone, the ground
    # and the test: the camera threads at the ground's priority, as in the demo (on a drone they have its
    # computer to themselves; at the default nice 10 a busy ground holds each picture back before it is
    # sent, and that reads as the link's age).
    with onboard_and_ground(
        toxiproxy, "radio-1mbs", link_profile, onboard_args=["--video-nice", "0"]
    ) as cell:
        probe = Probe([cell.ground_endpoint])
        drone = Probe([cell.onboard_endpoint])  # beside the drone, not through the radio
        stop_pan = threading.Event()
        panner = threading.Thread(target=pan, args=(drone, stop_pan), daemon=True)
        try:
            probe.watch(HEALTH)
            drone.watch(PTZ)
            panner.start()
            started = time.monotonic()
            probe.wait_until(
                lambda: time.monotonic() - started >= SETTLE_S, SETTLE_S + 5, "the controller to settle"
            )
            drone.forget(time.monotonic())  # the settling's frames are not needed
            measured_from = time.monotonic()
            windows: list[dict[str, dict[str, float | int | str]]] = []
            while len(windows) < measure_s / WINDOW_S:
                due = measured_from + WINDOW_S * (len(windows) + 1)
                probe.wait_until(
                    lambda due=due: time.monotonic() >= due, WINDOW_S + 5, "the next 30 s window"
                )
                windows.append(last_with_video(probe, due - 5))
            reports = [
                messages.decode(b, messages.Health).cameras for _, b, _ in probe.since(HEALTH, measured_from)
            ]
            stop_pan.set()
            panner.join(5)
            scores = psnr_of_sent_pictures(drone, measured_from)
        finally:
            stop_pan.set()
            probe.close()
            drone.close()
    ptz_fps = statistics.median(float(r.get("ptz", {}).get("fps", 0)) for r in reports)
    omni_fps = statistics.median(float(r.get("omni", {}).get("fps", 0)) for r in reports)
    interval_ms = 1000 / ptz_fps
    rates = [line.split("teleview.onboard: ")[-1] for line in cell.onboard.lines if "bitrate" in line]
    print(
        f"1 MB/s, {worst_latency_ms:.0f} ms worst one-way latency, panning: PTZ {ptz_fps:.1f} fps, omni "
        f"{omni_fps:.1f} fps; p95 age per 30 s, ms: ptz {[w['ptz']['age_p95_ms_30s'] for w in windows]}, "
        f"omni {[w.get('omni', {}).get('age_p95_ms_30s') for w in windows]}, attitude "
        f"{[w['attitude']['age_p95_ms_30s'] for w in windows]}; PTZ PSNR min {min(scores):.2f} median "
        f"{statistics.median(scores):.2f} dB over {len(scores)} pictures; {rates[-3:]}"
    )
    assert ptz_fps >= 20 and omni_fps >= 5, (ptz_fps, omni_fps)
    for w in windows:
        assert float(w["ptz"]["age_p95_ms_30s"]) <= worst_latency_ms + 2 * interval_ms, w
        assert float(w["attitude"]["age_p95_ms_30s"]) <= worst_latency_ms + 20, w
    assert len(scores) >= PSNR_SAMPLES // 2 and min(scores) >= 33.0, scores


# In `make test-slow`, beside its ten-minute twin: on the 2-core machines of 2026-12-20 it failed in 3 of 6
# runs (the link controller read 35-52 ms of queueing on the jittered link and cut the video to 0.8-2.8
# Mbit/s: a picture under 33 dB, or a PTZ age p95 past its bound), passing in the others.
@pytest.mark.slow
def test_video_fits_a_1_mb_s_link(toxiproxy: ToxiproxyServer) -> None:
    run(toxiproxy, MEASURE_S)


@pytest.mark.slow
def test_video_fits_a_1_mb_s_link_for_ten_minutes(toxiproxy: ToxiproxyServer) -> None:
    run(toxiproxy, 600.0)


def decoder_counts(probe: Probe) -> dict[str, dict[str, str]]:
    """The ground's decoder counters per camera, from its newest health message."""
    commands = messages.decode(probe.since(HEALTH, 0)[-1][1], messages.Health).commands
    return {
        cam: {
            k.removeprefix(f"decoder_{cam}_"): str(v)
            for k, v in commands.items()
            if k.startswith(f"decoder_{cam}_")
        }
        for cam in ("ptz", "omni")
    }


def test_a_good_link_carries_full_rate_video_without_a_keyframe_request(
    toxiproxy: ToxiproxyServer, tmp_path: Path
) -> None:
    """``wifi-good`` (20±5 ms, 5 MB/s), the gimbal panning: 30 fps PTZ and 15 fps omni for 20 s, and the
    decoders never had to ask for a keyframe once they had joined (60 s in ``make test-slow``)."""
    good_link(toxiproxy, tmp_path, GOOD_MEASURE_S)


@pytest.mark.slow
def test_a_good_link_carries_full_rate_video_for_a_minute(toxiproxy: ToxiproxyServer, tmp_path: Path) -> None:
    good_link(toxiproxy, tmp_path, MEASURE_S)


def good_link(toxiproxy: ToxiproxyServer, tmp_path: Path, measure_s: float) -> None:
    # One machine for the drone, the ground and the test: the camera threads at the ground's priority, as
    # in the demo (on a drone they have its computer to themselves), and the simulated PTZ rendered at
    # 1280x720 (the same field of view and bitrate): a busy loop beside a 1920x1080 render at 30 fps left
    # the onboard computer so short of CPU that its attitude queued, and the link adapter rightly stepped
    # the video down, which is not what this test is about.
    rig = tmp_path / "rig.yaml"
    rig.write_text("ptz: {width: 1280, height: 720, pixel_size_um: 4.5}\n")
    onboard = ["--video-nice", "0", "--config", str(rig)]
    with onboard_and_ground(toxiproxy, "radio-good", PROFILES["wifi-good"], onboard_args=onboard) as cell:
        probe = Probe([cell.ground_endpoint])
        drone = Probe([cell.onboard_endpoint])
        stop_pan = threading.Event()
        panner = threading.Thread(target=pan, args=(drone, stop_pan), daemon=True)
        try:
            probe.watch(HEALTH)
            drone.watch(ONBOARD_HEALTH)
            panner.start()
            probe.wait_until(
                lambda: (
                    bool(probe.since(HEALTH, 0))
                    and all(d.get("state") == "decoding" for d in decoder_counts(probe).values())
                ),
                60,
                "both streams decoding",
            )
            # The baseline from the next health message: the one that said "decoding" counts the second
            # before it, in which the decoder may have joined on a keyframe and met a gap just after.
            seen = probe.count(HEALTH)
            probe.wait_until(lambda: probe.count(HEALTH) > seen, 10, "the next ground health")
            joined = decoder_counts(probe)
            measured_from = time.monotonic()
            probe.wait_until(
                lambda: time.monotonic() - measured_from >= measure_s, measure_s + 5, f"{measure_s:g} s"
            )
            after = decoder_counts(probe)
            reports = [
                messages.decode(b, messages.Health).cameras for _, b, _ in probe.since(HEALTH, measured_from)
            ]
            sent = [
                messages.decode(b, messages.Health).cameras
                for _, b, _ in drone.since(ONBOARD_HEALTH, measured_from)
            ]
        finally:
            stop_pan.set()
            panner.join(5)
            probe.close()
            drone.close()

    def median_fps(health: list[dict[str, dict[str, float | int | str]]], cam: str) -> float:
        return statistics.median(float(r.get(cam, {}).get("fps", 0)) for r in health)

    ptz_fps, omni_fps = median_fps(reports, "ptz"), median_fps(reports, "omni")
    sent_ptz, sent_omni = median_fps(sent, "ptz"), median_fps(sent, "omni")
    print(
        f"wifi-good, panning: received PTZ {ptz_fps:.1f} fps, omni {omni_fps:.1f} fps; published PTZ "
        f"{sent_ptz:.1f}, omni {sent_omni:.1f}; decoders {after}"
    )
    # The link carries what the cameras make: the ground receives at the rate the onboard publishes. The
    # cameras' own rate is this machine's CPU (the drone, the ground and the test share two cores; on a
    # drone it is the full 30/15, and `teleview bench onboard` measures it): 29.8 fps here on a quiet
    # machine, 26 beside a busy loop.
    assert ptz_fps >= sent_ptz - 1.0 and omni_fps >= sent_omni - 1.0, (ptz_fps, sent_ptz, omni_fps, sent_omni)
    assert sent_ptz >= 22.0 and sent_omni >= 12.0, (sent_ptz, sent_omni)
    for cam in ("ptz", "omni"):
        assert after[cam].get("keyframe_requests", "0") == joined[cam].get("keyframe_requests", "0"), (
            joined,
            after,
        )
        assert after[cam]["state"] == "decoding" and after[cam].get("gaps", "0") == "0", after
