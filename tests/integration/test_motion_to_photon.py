"""Motion to photon through a late link: with 0.5, 1.0 and 1.5 s one-way latency between the drone and the
ground (Toxiproxy), a gimbal step reaches the predictive composite within the attitude's latency + 50 ms,
and the delayed view (no prediction) not before the injected latency.

Attitude and video share the link here, as on a drone with one radio, so the attitude carries the same
latency; the measurement runs from the gimbal's own measurement of the motion to the ground publishing a
view that shows it (by its metadata and by its picture).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from teleview.common import keys, messages
from teleview.common.geometry import euler_from_quat
from teleview.common.netem import Link, ToxiproxyServer, profile
from teleview.harness.processes import Probe, onboard_and_ground

V = "uav1"
COMPOSITE = f"teleview/{V}/view/composite"
DELAYED = f"teleview/{V}/view/delayed"
ATTITUDE = keys.gimbal_attitude(V)
STEP_DEG = 10.0
MOVED_DEG = 0.3


@dataclass
class LateLink:
    link: Link
    viewer: Probe  # on the ground: the views
    drone: Probe  # beside the onboard service: the commands and the gimbal's own attitude


@pytest.fixture(scope="module")
def late_link(toxiproxy: ToxiproxyServer) -> Iterator[LateLink]:
    # The latency changes between cases; the link controller would read each step as queueing and lower
    # the video (see teleview.onboard.link_adapt), which is not what this test measures.
    args = ["--ptz-fps", "15", "--no-adapt-to-link"]
    with onboard_and_ground(toxiproxy, "late-radio", onboard_args=args) as cell:
        viewer = Probe([cell.ground_endpoint])
        drone = Probe([cell.onboard_endpoint])
        try:
            viewer.watch(COMPOSITE)
            viewer.watch(DELAYED)
            drone.watch(ATTITUDE)
            try:
                viewer.wait_count(COMPOSITE, 30, 60)
            except AssertionError as exc:
                raise cell.explain(exc) from None
            yield LateLink(cell.link, viewer, drone)
        finally:
            viewer.close()
            drone.close()


def header(attachment: bytes | None) -> messages.CompositeHeader:
    return messages.decode(attachment or b"", messages.CompositeHeader)


def grey(jpeg: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE).astype(np.float32)


def yaw_deg(payload: bytes) -> float:
    return math.degrees(euler_from_quat(messages.decode(payload, messages.AttitudeSample).q)[0])


def first_moved(
    samples: list[tuple[float, bytes, bytes | None]], ref_yaw: float, ref_jpeg: bytes, floor: float
) -> tuple[int, int]:
    """Publish times (ns) of the first view whose yaw moved, and of the first whose picture moved."""
    ref = grey(ref_jpeg)
    meta = image = 0
    for _, jpeg, att in samples:
        h = header(att)
        if not meta and abs(h.yaw_deg - ref_yaw) > MOVED_DEG:
            meta = h.publish_ns
        if not image and float(np.mean(np.abs(grey(jpeg) - ref))) > max(4.0, 3 * floor):
            image = h.publish_ns
        if meta and image:
            break
    diffs = [round(float(np.mean(np.abs(grey(j) - ref))), 1) for _, j, _ in samples[::10]]
    assert meta and image, f"the view never showed the step (floor {floor:.1f}, differences {diffs})"
    return meta, image


def settled(viewer: Probe, key: str, window_s: float) -> bool:
    """The view's yaw held within 0.2° (IMU noise) for ``window_s``."""
    now = time.monotonic()
    recent = viewer.since(key, now - window_s)
    if not recent or recent[0][0] > now - window_s + 0.2:
        return False
    yaws = [header(a).yaw_deg for _, _, a in recent]
    return max(yaws) - min(yaws) < 0.2


@pytest.mark.parametrize("latency_s", [0.5, 1.0, 1.5])
def test_a_gimbal_step_through_a_late_link(late_link: LateLink, latency_s: float) -> None:
    viewer, drone = late_link.viewer, late_link.drone
    late_link.link.apply(profile("custom", latency_ms=latency_s * 1000))
    applied = time.monotonic()
    # Both views settle at the new latency: what is on display was sent after the change.
    viewer.wait_until(
        lambda: (
            time.monotonic() - applied > latency_s + 1.0
            and settled(viewer, COMPOSITE, 1.0)
            and settled(viewer, DELAYED, 1.0)
        ),
        latency_s * 2 + 20,
        "the views to settle at the new latency",
    )
    refs = {}
    for key in (COMPOSITE, DELAYED):
        # The delayed view changes at the camera's rate; its picture may still be catching up on a frame
        # or two after the yaw settled, so the noise floor is a percentile, not the largest difference.
        recent = viewer.since(key, time.monotonic() - 2.0)
        ref = grey(recent[-1][1])
        diffs = [float(np.mean(np.abs(grey(j) - ref))) for _, j, _ in recent[:-1]]
        floor = float(np.percentile(diffs, 75)) if diffs else 0.0
        refs[key] = (header(recent[-1][2]).yaw_deg, recent[-1][1], floor)
    att_yaw = yaw_deg(drone.since(ATTITUDE, 0)[-1][1])
    commanded = time.monotonic()
    drone.put(
        keys.gimbal_cmd(V),
        messages.encode(
            messages.GimbalCommand(
                sent_ns=time.time_ns(), mode="angle", yaw=att_yaw + STEP_DEG, pitch=0.0, source="test"
            )
        ),
    )
    viewer.wait_until(
        lambda: any(
            abs(header(a).yaw_deg - refs[DELAYED][0]) > STEP_DEG / 2
            for _, _, a in viewer.since(DELAYED, commanded)
        ),
        latency_s + 10,
        "the delayed view to show the step",
    )
    motion_ns = next(
        messages.decode(b, messages.AttitudeSample).capture_ns
        for _, b, _ in drone.since(ATTITUDE, commanded)
        if abs(yaw_deg(b) - att_yaw) > MOVED_DEG
    )
    comp = first_moved(viewer.since(COMPOSITE, commanded), *refs[COMPOSITE])
    dly = first_moved(viewer.since(DELAYED, commanded), *refs[DELAYED])
    ms = [round((t - motion_ns) / 1e6) for t in (*comp, *dly)]
    print(
        f"latency {latency_s:g} s: motion to photon, ms (metadata/picture): predictive {ms[0]}/{ms[1]}, "
        f"delayed {ms[2]}/{ms[3]}"
    )
    assert max(ms[:2]) <= latency_s * 1000 + 50, ms
    assert min(ms[2:]) >= latency_s * 1000, ms


def test_a_rate_command_moves_the_view_before_the_late_attitude_shows_it(late_link: LateLink) -> None:
    """The ground hears the operator's rate command (as the operator sends it to both, here from the two
    probes) and predicts the gimbal's response to it: over a 0.2 s link the predictive view turns before any
    attitude sample showing the turn can have reached the ground, and its picture turns with it."""
    viewer, drone = late_link.viewer, late_link.drone
    latency_s = 0.2
    late_link.link.apply(profile("custom", latency_ms=latency_s * 1000))
    applied = time.monotonic()
    # Settled: the frames an earlier case's longer latency still held back have arrived (up to 1.5 s).
    viewer.wait_until(
        lambda: time.monotonic() - applied > 3.0 and settled(viewer, COMPOSITE, 1.0),
        20,
        "the view to settle at the new latency",
    )
    recent = viewer.since(COMPOSITE, time.monotonic() - 2.0)
    ref = grey(recent[-1][1])
    floor = float(np.percentile([float(np.mean(np.abs(grey(j) - ref))) for _, j, _ in recent[:-1]], 75))
    ref_view = (header(recent[-1][2]).yaw_deg, recent[-1][1], floor)
    att_yaw = yaw_deg(drone.since(ATTITUDE, 0)[-1][1])

    def command(yaw_rate: float) -> None:
        cmd = messages.encode(messages.GimbalCommand(sent_ns=time.time_ns(), yaw=yaw_rate, source="test"))
        viewer.put(keys.gimbal_cmd(V), cmd)
        drone.put(keys.gimbal_cmd(V), cmd)

    commanded = time.monotonic()
    key_held = threading.Event()  # never set: its wait paces the commands, as a held key sends them
    for _ in range(4):  # 0.4 s, within the onboard's command watchdog
        command(30.0)
        key_held.wait(0.1)
    command(0.0)
    viewer.wait_until(
        lambda: any(abs(yaw_deg(b) - att_yaw) > MOVED_DEG for _, b, _ in drone.since(ATTITUDE, commanded)),
        5,
        "the gimbal to turn",
    )
    motion_ns = next(
        messages.decode(b, messages.AttitudeSample).capture_ns
        for _, b, _ in drone.since(ATTITUDE, commanded)
        if abs(yaw_deg(b) - att_yaw) > MOVED_DEG
    )
    viewer.wait_until(
        lambda: len(viewer.since(COMPOSITE, commanded)) > 30, 10, "composites after the command"
    )
    meta, image = first_moved(viewer.since(COMPOSITE, commanded), *ref_view)
    ms = [round((t - motion_ns) / 1e6) for t in (meta, image)]
    print(
        f"rate command over a {latency_s:g} s link: view turned {ms} ms after the gimbal (metadata/picture)"
    )
    # Without the command, no view can turn before the turned attitude arrives: motion + the latency.
    assert max(ms) < latency_s * 1000, ms
