"""The display loop's pacer: the display rate while composing is cheap, slower when it is not, and back."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest

from teleview.common.config import ConfigError
from teleview.common.messages import STAGES
from teleview.common.rig import RigConfig
from teleview.ground.pacing import (
    LEAST_SHARE_FACTOR,
    PRESSURE_HIGH,
    PRESSURE_LOW,
    SYNC_WINDOW_NS,
    CpuPressure,
    DisplayClock,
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
    """A section built in code is checked by the section's own constraints, as a file would be."""
    rig = RigConfig()
    with pytest.raises(ConfigError, match=r"ground: look_ahead: Expected `float` <= 0\.2"):
        GroundService(
            msgspec.structs.replace(rig, ground=msgspec.structs.replace(rig.ground, look_ahead=0.5))
        )
    still = msgspec.structs.replace(rig, ground=msgspec.structs.replace(rig.ground, look_ahead=0.0))
    assert GroundService(still).ahead_ns == 0


def simulate_clock(
    clock: DisplayClock, *, display_hz: float, attitude_hz: float, seconds: float, phase_ns: int = 3 * MS
) -> list[tuple[int, int]]:
    """Run ``clock`` against attitude samples arriving at ``attitude_hz``: (start, newest sample's arrival)
    of every composite. Time moves to whichever comes first: the next sample or the time the clock asked
    to be woken at."""
    interval = round(1e9 / display_hz)
    arrivals = [phase_ns + round(i * 1e9 / attitude_hz) for i in range(int(seconds * attitude_hz) + 1)]
    now, newest, starts = 0, 0, []
    k = 0  # the next sample
    end = round(seconds * 1e9)
    while now < end:
        wait = clock.wait_ns(now, interval, attitude_ns=newest, command=False)
        if wait == 0:
            starts.append((now, newest))
            clock.started(now, interval)
            continue
        if k < len(arrivals) and arrivals[k] <= now + wait:
            now, newest = arrivals[k], arrivals[k]
            k += 1
        else:
            now += wait
    return starts


@pytest.mark.parametrize("attitude_hz", [97.0, 100.0, 200.0, 50.0])
def test_composites_start_as_the_attitude_samples_arrive_at_the_display_rate(attitude_hz: float) -> None:
    starts = simulate_clock(DisplayClock(start_ns=0), display_hz=60.0, attitude_hz=attitude_hz, seconds=10.0)
    assert len(starts) == pytest.approx(600, abs=2)  # the display rate is kept
    gaps = np.diff([s for s, _ in starts])
    assert gaps.min() >= 1e9 / 60 - 2 * SYNC_WINDOW_NS  # never two in a burst
    waits = np.array([s - a for s, a in starts[1:]])
    if attitude_hz >= 100:  # a sample within 5 ms of every tick: each composite starts as one arrives
        assert np.all(waits == 0)
    else:  # 20 ms apart: half the ticks have one near them, the rest start on the tick (10 ms on average)
        assert np.mean(waits) <= 6 * MS and waits.max() <= 20 * MS


def test_on_the_clock_alone_a_composite_waits_half_an_attitude_period() -> None:
    # 97 Hz: the samples meet the ticks at every phase, as a real gimbal's would
    starts = simulate_clock(DisplayClock(sync=False), display_hz=60.0, attitude_hz=97.0, seconds=10.0)
    assert len(starts) == pytest.approx(600, abs=2)
    waits = np.array([s - a for s, a in starts[1:]])
    assert np.mean(waits) == pytest.approx(1e9 / 97 / 2, rel=0.1)


def test_a_command_starts_a_composite_at_once_but_not_in_a_burst() -> None:
    clock = DisplayClock(start_ns=0)
    interval = 16 * MS
    clock.started(0, interval)
    assert clock.wait_ns(4 * MS, interval, attitude_ns=0, command=True) == 8 * MS  # 3/4 of the interval
    assert clock.wait_ns(12 * MS, interval, attitude_ns=0, command=True) == 0
    with pytest.raises(ValueError, match="sync window"):
        DisplayClock(window_ns=-1)
