"""The display loop's pacer: the display rate while composing is cheap, slower when it is not, and back."""

from __future__ import annotations

from pathlib import Path

import pytest

from teleview.common.messages import STAGES
from teleview.common.rig import RigConfig
from teleview.ground.pacing import (
    LEAST_SHARE_FACTOR,
    PRESSURE_HIGH,
    PRESSURE_LOW,
    CpuPressure,
    RenderPacer,
    share_factor,
)
from teleview.ground.service import GroundService
from teleview.ground.stages import FrameTimes, StageStats

MS = 1_000_000


def test_cheap_composites_run_at_the_display_rate() -> None:
    pacer = RenderPacer(60.0)
    for _ in range(20):
        pacer.record(4 * MS)
    assert pacer.interval_ns == pacer.period_ns
    assert pacer.rate_hz == pytest.approx(60.0, rel=1e-3)


def test_costly_composites_slow_the_loop_to_its_share_and_it_recovers() -> None:
    pacer = RenderPacer(60.0, share=0.5)
    for _ in range(60):
        pacer.record(31 * MS)  # a slow machine's 1280x720 composite
    assert pacer.interval_ns == pytest.approx(62 * MS, rel=0.01)  # busy half the time, not all of it
    assert pacer.rate_hz < 17
    for _ in range(60):
        pacer.record(2 * MS)  # the machine frees up
    assert pacer.interval_ns == pacer.period_ns


def test_a_single_slow_composite_does_not_halve_the_rate() -> None:
    pacer = RenderPacer(60.0, share=0.5, alpha=0.2)
    for _ in range(30):
        pacer.record(4 * MS)
    pacer.record(40 * MS)  # one scheduler stall
    assert pacer.rate_hz > 30


@pytest.mark.parametrize(("rate", "share"), [(0.5, 0.5), (60.0, 0.0), (60.0, 1.5)])
def test_bad_settings_are_refused(rate: float, share: float) -> None:
    with pytest.raises(ValueError, match=r"rate|share"):
        RenderPacer(rate, share=share)


def test_stages_add_up_to_the_age_at_publication() -> None:
    t = FrameTimes(capture_ns=0, publish_ns=30 * MS, arrival_ns=32 * MS, taken_ns=33 * MS, decoded_ns=40 * MS)
    stages = t.stages_ms(display_ns=50 * MS, published_ns=56 * MS)
    assert list(stages) == list(STAGES)
    assert stages == {"onboard": 30, "link": 2, "held": 1, "decode": 7, "to_compose": 10, "compose": 6}
    assert sum(stages.values()) == 56


def test_stage_summary_per_stream() -> None:
    stats = StageStats(keep=10)
    for i in range(20):
        stats.add("ptz", dict.fromkeys(STAGES, float(i)))
    summary = stats.summary()["ptz"]
    assert summary["decode_p50_ms"] == pytest.approx(14.5)  # only the last ten are kept
    assert summary["total_p50_ms"] == pytest.approx(14.5 * len(STAGES))


def test_the_share_falls_with_the_machines_cpu_pressure(tmp_path: Path) -> None:
    psi = tmp_path / "cpu"
    psi.write_text("some avg10=0.00 avg60=0.00 avg300=0.00 total=1000000\nfull avg10=0 total=0\n")
    pressure = CpuPressure(psi, window_s=1.0)
    assert pressure.available and pressure.update(now_s=100.0) == 0.0  # the first reading: a baseline
    psi.write_text("some avg10=50.00 avg60=0.00 avg300=0.00 total=1500000\n")  # 0.5 s stalled in 1 s
    assert pressure.update(now_s=100.5) == 0.0  # within the window: the last value
    assert pressure.update(now_s=101.0) == pytest.approx(0.5)
    pacer = RenderPacer(60.0, share=0.5, pressure=pressure)
    assert pacer.effective_share == pytest.approx(0.5 * share_factor(0.5))
    for _ in range(60):
        pacer.record(10 * MS)
    assert pacer.interval_ns == pytest.approx(10 * MS / pacer.effective_share, rel=0.01)  # 10 ms / 0.35


def test_share_factor_from_low_to_high_pressure() -> None:
    assert share_factor(0.0) == share_factor(PRESSURE_LOW) == 1.0
    assert share_factor(PRESSURE_HIGH) == pytest.approx(LEAST_SHARE_FACTOR)
    assert share_factor(1.0) == pytest.approx(LEAST_SHARE_FACTOR)
    mid = share_factor((PRESSURE_LOW + PRESSURE_HIGH) / 2)
    assert LEAST_SHARE_FACTOR < mid < 1.0


def test_no_psi_no_change(tmp_path: Path) -> None:
    pressure = CpuPressure(tmp_path / "missing")
    assert not pressure.available and pressure.update() == 0.0
    assert RenderPacer(60.0, share=0.5, pressure=pressure).effective_share == 0.5


def test_the_ground_refuses_a_look_ahead_beyond_a_fifth_of_a_second() -> None:
    with pytest.raises(ValueError, match=r"look-ahead must be within 0\.\.0\.2 s, got 0\.5"):
        GroundService(RigConfig(), ahead_s=0.5)
    assert GroundService(RigConfig(), ahead_s=0.0).ahead_ns == 0
