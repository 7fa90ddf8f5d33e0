"""``teleview bench fidelity``'s scoring, on pictures whose scores are known: the regions of a composite,
PSNR over a region, the PTZ frame a view was made of, and when the still omni reached its bar."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleview.common import messages
from teleview.common.geometry import quat_from_euler
from teleview.common.rig import RigConfig
from teleview.demo.bench_fidelity import Recording, Segment, pan_rate
from teleview.demo.fidelity_score import Scored, Truth, _reached, masked_psnr, segment_of, summarize
from teleview.ground.compositor import Compositor, Frame
from teleview.ground.history import AttitudeHistory
from teleview.ground.regions import OMNI, PTZ, SEAM
from teleview.sim.render import render_omni_fast, render_ptz_fast
from teleview.sim.world import World, default_world


@pytest.fixture(scope="module")
def world() -> World:
    return default_world()


def test_masked_psnr_counts_only_the_region() -> None:
    a = np.zeros((10, 20, 3), np.uint8)
    b = a.copy()
    b[:, 10:] = 10  # the right half off by 10 grey levels in every channel
    left = np.zeros((10, 20), bool)
    left[:, :10] = True
    assert masked_psnr(a, b, left) == 99.0
    assert masked_psnr(a, b, ~left) == pytest.approx(10 * math.log10(255**2 / 100))
    assert masked_psnr(a, b, None) == pytest.approx(10 * math.log10(255**2 / 50))


def test_the_regions_follow_the_turn(world: World) -> None:
    """Turned 20° right of the PTZ frame: the PTZ footprint on the left, the omni fill on the right, and
    a seam band between them (and along the frame's top and bottom edges, which show too); nothing is
    empty (the omni sees all around)."""
    rig = RigConfig()
    compositor = Compositor(rig)
    q0, q1 = quat_from_euler(0.0, 0.0), quat_from_euler(math.radians(20.0), 0.0)
    history = AttitudeHistory()
    history.add(0, q0)
    history.add(1_000_000_000, q1)
    ptz = Frame(render_ptz_fast(world, rig.ptz.model(), q0, 5.0), 0, 5.0)
    omni = rig.omni
    omni_image = render_omni_fast(world, omni.camera(), omni.r_bo(), omni.t_bo())
    size = (320, 180)
    compositor.compose(
        mode="predictive", ptz=ptz, omni=Frame(omni_image, 0), gimbal=history, display_ns=10**9, size=size
    )
    labels = compositor.regions(size)
    assert labels.shape == (180, 320)
    middle = labels[50:130]  # the PTZ frame's top and bottom edges show too: seams along them
    assert (middle[:, :40] == PTZ).all() and (middle[:, -40:] == OMNI).all()
    row = labels[90]
    first_omni = int(np.argmax(row == OMNI))
    assert (row[:first_omni] != OMNI).all() and SEAM in row[:first_omni]  # PTZ, then the seam, then omni
    assert set(np.unique(labels)) == {PTZ, SEAM, OMNI}


def header(capture_ns: int, yaw: float, seq: int, *, repeat: bool = False) -> messages.FrameHeader:
    q = quat_from_euler(math.radians(yaw), 0.0)
    return messages.FrameHeader(
        seq=seq,
        repeat=repeat,
        camera="ptz",
        capture_ns=capture_ns,
        publish_ns=capture_ns,
        width=1920,
        height=1080,
        codec="h264",
        focal_mm=5.0,
        sim_q=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
    )


def test_the_truth_is_the_true_pointing_between_frames(world: World) -> None:
    """Between two frames' true pointings the truth slerps; a view's frame is the picture its number
    names, not a repeat of it."""
    frames = [header(0, 0.0, 1), header(33_000_000, 1.0, 2), header(66_000_000, 2.0, 2, repeat=True)]
    truth = Truth(world, RigConfig(), frames)
    assert truth.covers(50_000_000) and not truth.covers(70_000_000)
    yaw = math.degrees(2 * math.atan2(truth.pointing.at(49_500_000)[3], truth.pointing.at(49_500_000)[0]))
    assert yaw == pytest.approx(1.5, abs=1e-6)
    found = truth.ptz_frame(2)
    assert found is not None and found.capture_ns == 33_000_000 and not found.repeat
    assert truth.ptz_frame(3) is None


def test_the_summary_is_by_delay_motion_view_and_region() -> None:
    pan = Segment(1.0, "pan", 0, 10)
    scored = [
        Scored(
            pan, "composite", {"all": p, "omni": p - 2}, {"all": p + 1, "omni": p}, {"all": 1.0, "omni": 0.1}
        )
        for p in (30.0, 32.0, 34.0)
    ] + [Scored(pan, "delayed", {"all": 20.0}, {"all": 21.0}, {"all": 1.0})]
    rows = {(r.view, r.region): r for r in summarize("wifi-good", scored)}
    assert set(rows) == {("predictive", "all"), ("predictive", "omni"), ("delayed", "all")}
    r = rows[("predictive", "omni")]
    assert (r.psnr_p50, r.offline_p50, r.coverage, r.views) == (30.0, 32.0, 0.1, 3)
    assert r.psnr_p5 == pytest.approx(28.2)
    assert segment_of([pan], 5) is pan and segment_of([pan], 10) is None


def test_the_bar_is_reached_after_the_mark_and_not_before() -> None:
    scores = [(0, 25.0), (10**9, 29.0), (2 * 10**9, 30.5), (3 * 10**9, 31.0)]
    assert _reached(scores, 0) == 2.0
    assert _reached(scores, 2_500_000_000) == 0.5
    assert _reached([(0, 31.0)], 10**9) is None
    assert Recording("clean").views == []


def test_the_pan_swings_about_where_it_started() -> None:
    rates = [pan_rate(t / 10)[1] for t in range(80)]
    yaw = np.cumsum(rates) / 10
    assert max(yaw) == pytest.approx(30.0, abs=3.1) and min(yaw) == pytest.approx(-30.0, abs=3.1)
