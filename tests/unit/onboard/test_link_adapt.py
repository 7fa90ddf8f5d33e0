"""The link controller: it starts conservatively, steps down on queueing or loss (confirmed by two
reports), waits for the queue to drain, climbs back on good reports, and not soon to a level that failed."""

from __future__ import annotations

from teleview.common.messages import CameraFeedback, LinkFeedback
from teleview.onboard.link_adapt import (
    LADDER,
    RETRY_AFTER_S,
    START_LEVEL,
    Configured,
    LinkAdapter,
)


def report(p50_ms: float, p95_ms: float, lost: int = 0) -> LinkFeedback:
    att = CameraFeedback(fps=100, age_p50_ms=p50_ms, age_p95_ms=p95_ms, age_min_ms=p50_ms / 2, bytes_per_s=0)
    ptz = CameraFeedback(
        fps=10, age_p50_ms=p50_ms, age_p95_ms=p95_ms, age_min_ms=p50_ms, bytes_per_s=1e5, lost=lost
    )
    return LinkFeedback(stamp_ns=0, cameras={"attitude": att, "ptz": ptz})


def adapter() -> LinkAdapter:
    return LinkAdapter({"ptz": Configured(85, 1.0, 30.0), "omni": Configured(85, 1.0, 15.0)})


def test_no_report_keeps_the_configured_settings_and_the_first_starts_low() -> None:
    a = adapter()
    assert not a.engaged
    assert a.update(report(80, 120), now=0.0) == START_LEVEL
    ptz, omni = a.applied("ptz"), a.applied("omni")
    assert ptz.quality == min(85, LADDER[START_LEVEL].quality) and ptz.scale == LADDER[START_LEVEL].scale
    assert omni.max_fps == ptz.max_fps / 2  # the omni only fills: half the rate on a constrained link


def test_queueing_steps_down_after_two_reports_and_holds_while_it_drains() -> None:
    a = adapter()
    t = 0.0
    a.update(report(80, 120), now=t)
    for _ in range(4):  # a clean link: climbs
        t += 0.5
        a.update(report(80, 120), now=t)
    climbed = a.level
    assert climbed < START_LEVEL
    t += 0.5
    assert a.update(report(200, 260), now=t) == climbed  # one late report: not yet
    t += 0.5
    assert a.update(report(200, 260), now=t) == climbed + 1  # confirmed: one step down
    t += 0.1
    assert a.update(report(400, 500), now=t) == climbed + 1  # holding while the queue drains
    t += 2.0
    assert a.update(report(900, 1000), now=t) == climbed + 3  # severe: two steps at once


def test_loss_steps_down_and_a_failed_level_is_not_retried_soon() -> None:
    a = adapter()
    a.update(report(80, 120), now=0.0)
    a.update(report(80, 120, lost=3), now=1.5)
    assert a.update(report(80, 120, lost=3), now=2.0) == START_LEVEL + 1
    t = 3.5
    for _ in range(10):  # good reports, but START_LEVEL congested the link a moment ago
        t += 0.5
        a.update(report(80, 120), now=t)
    assert a.level == START_LEVEL + 1
    t = 2.0 + RETRY_AFTER_S + 1
    a.update(report(80, 120), now=t)
    assert a.update(report(80, 120), now=t + 0.5) == START_LEVEL
