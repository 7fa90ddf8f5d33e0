"""``teleview bench fidelity`` as a user runs it, briefly: onboard and ground as processes through a
Toxiproxy link, the gimbal still, panning and stepping, every view scored against the simulator's truth
and its offline twin, by region, and the still omni picture the ground holds."""

from __future__ import annotations

import json
from pathlib import Path

from teleview.harness.processes import run_teleview


def test_the_live_views_are_scored_by_region_beside_their_twin(tmp_path: Path) -> None:
    out_path = tmp_path / "fidelity.json"
    out = run_teleview(
        "bench",
        "fidelity",
        "--profile",
        "wifi-good",
        "--duration",
        "3",
        "--delay",
        "0",
        "--json",
        str(out_path),
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    doc = json.loads(out_path.read_text())
    rows = {(r["motion"], r["view"], r["region"]): r for r in doc["runs"]}
    assert {m for m, _, _ in rows} == {"still", "pan", "step"}
    assert {("pan", "predictive", region) for region in ("all", "ptz", "omni", "seam")} <= set(rows)
    for r in doc["runs"]:
        assert r["profile"] == "wifi-good" and r["delay_s"] == 0.0 and r["views"] > 0
        assert 0 < r["coverage"] <= 1 and r["psnr_p5"] <= r["psnr_p50"]
    pan = {region: rows[("pan", "predictive", region)] for region in ("ptz", "omni", "seam")}
    assert abs(sum(r["coverage"] for r in pan.values()) - 1.0) < 0.02  # the regions tile the view
    # The prediction shows where the gimbal points now; the delayed view where it pointed.
    assert rows[("pan", "predictive", "all")]["psnr_p50"] > rows[("pan", "delayed", "all")]["psnr_p50"] + 3
    # The twin has the same frames uncompressed: a still PTZ is no worse there than live.
    still = rows[("still", "predictive", "ptz")]
    assert still["offline_p50"] >= still["psnr_p50"] - 0.5, still
    omni = doc["omni_still"]["wifi-good"]
    assert omni["requested_keyframe_s"] is not None and omni["requested_keyframe_s"] <= 2.0, omni
    assert omni["first_keyframe_s"] is not None and omni["least_after_db"] >= 30.0, omni
    quality = doc["ground_quality"]["wifi-good"]  # the ground's health says each stream's coded quality
    for camera in ("ptz", "omni"):
        assert quality[camera]["coded_qp"] > 0 and quality[camera]["coded_bpp"] > 0, quality
    assert "reached 30 dB" in out.stdout and "wifi-good" in out.stdout
