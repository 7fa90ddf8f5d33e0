"""The inter-coded streams' bitrate: cut at once on queueing or loss, grown slowly while the queue is at
its floor, the PTZ served first."""

from __future__ import annotations

import pytest

from teleview.common.messages import CameraFeedback, LinkFeedback
from teleview.onboard.link_adapt import Configured, LinkAdapter
from teleview.onboard.rate_control import DECREASE, GROWTH_PER_S, MIN_TOTAL_BPS, BitrateController

MBPS = 1_000_000


def test_it_starts_at_half_the_streams_most_and_grows_eight_percent_a_second() -> None:
    c = BitrateController({"ptz": 4 * MBPS, "omni": 2 * MBPS})
    assert c.target_bps == 3 * MBPS
    for i in range(21):  # ten seconds of reports, the queue at its floor
        c.update(i * 0.5, queue_s=0.0, overuse=False, at_floor=True, delivered_bps=c.target_bps)
    assert c.target_bps == pytest.approx(min(6 * MBPS, 3 * MBPS * (1 + GROWTH_PER_S) ** 10), rel=1e-6)
    for i in range(21, 80):
        c.update(i * 0.5, queue_s=0.0, overuse=False, at_floor=True, delivered_bps=c.target_bps)
    assert c.target_bps == 6 * MBPS  # never above what the streams may use


def test_overuse_cuts_to_what_arrived_then_holds_while_the_queue_drains() -> None:
    c = BitrateController({"ptz": 4 * MBPS, "omni": 2 * MBPS})
    c.update(0.0, queue_s=0.0, overuse=False, at_floor=True, delivered_bps=0)
    c.update(0.5, queue_s=0.05, overuse=True, delivered_bps=2.5 * MBPS, at_floor=False)
    assert c.target_bps == 3 * MBPS  # one report over the mark is not overuse yet
    c.update(1.0, queue_s=0.05, overuse=True, delivered_bps=2 * MBPS, at_floor=False)
    assert c.target_bps == pytest.approx(DECREASE * 2 * MBPS)
    cut = c.target_bps
    # Still queueing within the hold (2 x the queue, at least 1 s): no second cut for the same queue.
    c.update(1.5, queue_s=0.05, overuse=True, delivered_bps=1 * MBPS, at_floor=False)
    assert c.target_bps == cut
    c.update(1.8, queue_s=0.0, overuse=False, at_floor=True, delivered_bps=cut)  # drained, still held
    assert c.target_bps == cut
    c.update(2.5, queue_s=0.0, overuse=False, at_floor=True, delivered_bps=cut)
    assert c.target_bps > cut
    for i in range(50):  # a link that never lets anything through still gets a picture now and then
        c.update(3.0 + i * 2.0, queue_s=0.5, overuse=True, delivered_bps=0.0, at_floor=False)
    assert c.target_bps == MIN_TOTAL_BPS


@pytest.mark.parametrize(
    ("queue_s", "lossy", "cut"),
    [(0.05, False, False), (0.15, False, True), (0.0, True, True)],
)
def test_loss_or_a_severe_queue_cuts_at_once_one_late_report_does_not(
    queue_s: float, lossy: bool, cut: bool
) -> None:
    c = BitrateController({"ptz": 4 * MBPS, "omni": 2 * MBPS})
    c.update(0.0, queue_s=0.0, overuse=False, at_floor=False, delivered_bps=0)
    c.update(
        0.5, queue_s=queue_s, overuse=queue_s > 0.02, at_floor=False, delivered_bps=2 * MBPS, lossy=lossy
    )
    assert c.target_bps == (pytest.approx(DECREASE * 2 * MBPS) if cut else 3 * MBPS)
    c.update(1.0, queue_s=0.0, overuse=False, at_floor=False, delivered_bps=2 * MBPS)
    c.update(1.5, queue_s=0.05, overuse=True, at_floor=False, delivered_bps=2 * MBPS)
    assert c.decreases == int(cut)  # the run of overuse reports starts again after a good one


@pytest.mark.parametrize(
    ("total", "ptz", "omni"),
    [(6 * MBPS, 4 * MBPS, 2 * MBPS), (3 * MBPS, 2.4 * MBPS, 0.6 * MBPS), (5 * MBPS, 4 * MBPS, 1 * MBPS)],
)
def test_the_ptz_is_served_first(total: float, ptz: float, omni: float) -> None:
    c = BitrateController({"ptz": 4 * MBPS, "omni": 2 * MBPS})
    c.target_bps = total
    assert c.split() == {"ptz": round(ptz), "omni": round(omni)}


def test_the_link_adapter_gives_coded_streams_a_bitrate_and_every_picture() -> None:
    adapter = LinkAdapter(
        {"ptz": Configured(85, 1.0, 30.0, 4 * MBPS), "omni": Configured(85, 1.0, 15.0, 2 * MBPS)}
    )
    report = LinkFeedback(
        stamp_ns=0,
        cameras={
            "attitude": CameraFeedback(
                fps=100, age_p50_ms=80, age_p95_ms=120, age_min_ms=80, bytes_per_s=5000
            ),
            "ptz": CameraFeedback(fps=30, age_p50_ms=90, age_p95_ms=130, age_min_ms=85, bytes_per_s=300_000),
        },
    )
    adapter.update(report, now=0.0)
    adapter.update(report, now=0.5)
    ptz = adapter.applied("ptz")
    assert ptz.bitrate_bps == adapter.split_now()["ptz"] > 0 and ptz.max_fps >= 30 and ptz.scale == 1.0
    lossy = LinkFeedback(
        stamp_ns=1,
        cameras={
            **report.cameras,
            "ptz": CameraFeedback(
                fps=30, age_p50_ms=90, age_p95_ms=130, age_min_ms=85, bytes_per_s=250_000, lost=3
            ),
        },
    )
    before = adapter.applied("ptz").bitrate_bps
    adapter.update(lossy, now=1.0)
    assert adapter.applied("ptz").bitrate_bps < before  # frames lost on the way: cut at once
