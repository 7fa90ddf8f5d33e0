"""``teleview bench tls`` measures both links: the attitude and the frames arrive over plain TCP and over
TLS with mutual authentication, through one router, and each gets its figures."""

from __future__ import annotations

import json
from pathlib import Path

from teleview.harness.processes import run_teleview


def test_the_tls_bench_measures_attitude_and_frames_on_both_links(tmp_path: Path) -> None:
    out = tmp_path / "tls.json"
    done = run_teleview("bench", "tls", "--seconds", "2", "--rounds", "1", "--json", str(out), timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    figures = json.loads(out.read_text())
    for link in ("tcp", "tls"):
        assert figures[link]["attitude_ms"]["n"] > 20, figures
        assert figures[link]["frame_ms"]["n"] > 2, figures
        assert 0 < figures[link]["attitude_ms"]["p50"] < 1000, figures
    assert "TLS adds" in done.stdout
