"""The ``teleview`` command as a user runs it: real processes, real files, exit codes and output."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from teleview.harness.processes import run_teleview


def run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return run_teleview(*args, timeout=timeout)


def test_help_lists_the_subcommands() -> None:
    out = run("--help")
    assert out.returncode == 0
    assert "eval" in out.stdout and "bench" in out.stdout
    sub = run("eval", "prediction", "--help")
    assert sub.returncode == 0 and "--scene-image" in sub.stdout and "--plane-distance" in sub.stdout


@pytest.fixture(scope="module")
def acceptance(
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[tuple[str, str, float, float], dict[str, float]]:
    """One run of the acceptance subset: tau = 1.0 s at 30 °/s, the zoom cases, the ±40° yaw offsets."""
    path = tmp_path_factory.mktemp("eval") / "scores.json"
    out = run("eval", "prediction", "--delays", "1.0", "--rates", "30", "--json", str(path))
    assert out.returncode == 0, out.stderr
    assert "eval prediction" in out.stderr  # the progress bar
    assert "predictive" in out.stdout and "yaw+40" in out.stdout
    data = json.loads(path.read_text())
    rows = {}
    for c in data["cases"]:
        assert set(c) == {"mode", "delay_s", "rate_deg_s", "case", "psnr_db", "ssim", "valid_fraction"}
        rows[(c["case"], c["mode"], c["delay_s"], c["rate_deg_s"])] = c
    return rows


def test_predictive_beats_delayed_and_warp_only(acceptance: dict) -> None:  # type: ignore[type-arg]
    pred = acceptance[("rotation", "predictive", 1.0, 30.0)]
    assert pred["valid_fraction"] == 1.0
    assert pred["psnr_db"] >= acceptance[("rotation", "delayed", 1.0, 30.0)]["psnr_db"] + 6
    assert pred["psnr_db"] >= acceptance[("rotation", "warp-only", 1.0, 30.0)]["psnr_db"] + 3


def test_predictive_beats_paper_at_forty_degrees_off_axis(acceptance: dict) -> None:  # type: ignore[type-arg]
    for case in ("yaw+40", "yaw-40"):
        pred = acceptance[(case, "predictive", 1.0, 30.0)]
        paper = acceptance[(case, "paper", 1.0, 30.0)]
        assert pred["psnr_db"] > paper["psnr_db"] and pred["ssim"] > paper["ssim"]
        assert pred["valid_fraction"] == 1.0 and paper["valid_fraction"] < 1.0


def test_any_picture_and_an_inspection_plane(tmp_path: Path) -> None:
    picture = tmp_path / "bridge.jpg"
    rng = np.random.default_rng(0)
    noise = cv2.resize(
        rng.integers(0, 255, (64, 128, 3), dtype=np.uint8), (2048, 1024), interpolation=cv2.INTER_CUBIC
    )
    cv2.imwrite(str(picture), noise)
    path = tmp_path / "plane.json"
    args = "--plane-distance 8 --delays 0.5 --rates 10 --size 480x270 --imu-noise-deg 0 --lag-s 0.1"
    out = run(
        "eval",
        "prediction",
        "--scene-image",
        str(picture),
        *args.split(),
        "--no-progress",
        "--json",
        str(path),
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(path.read_text())
    assert data["settings"]["plane_distance_m"] == 8.0 and data["settings"]["output"] == [480, 270]
    assert data["settings"]["gimbal"] == {"rate_limit_deg_s": 120.0, "lag_s": 0.1, "imu_noise_deg": 0.0}
    assert len(data["cases"]) == 5 * 4


def test_bad_arguments_are_named(tmp_path: Path) -> None:
    missing = run("eval", "prediction", "--scene-image", str(tmp_path / "nope.png"), "--no-progress")
    assert missing.returncode == 2 and "nope.png" in missing.stderr
    rig = tmp_path / "rig.yaml"
    rig.write_text("ptz:\n  focal_max_mm: -1\n")
    bad_rig = run("eval", "prediction", "--config", str(rig), "--no-progress")
    assert bad_rig.returncode == 2 and f"{rig}: ptz.focal_max_mm" in bad_rig.stderr
    size = run("eval", "prediction", "--size", "big")
    assert size.returncode == 2 and "WIDTHxHEIGHT" in size.stderr
    plane = run("eval", "prediction", "--plane-distance", "-3", "--no-progress")
    assert plane.returncode == 2 and "--plane-distance must be positive" in plane.stderr
    noise = run("eval", "prediction", "--imu-noise-deg", "-1", "--no-progress")
    assert noise.returncode == 2 and "imu_noise_deg must be >= 0" in noise.stderr


def test_bench_compositor_writes_its_figures(tmp_path: Path) -> None:
    path = tmp_path / "bench.json"
    out = run("bench", "compositor", "--iterations", "5", "--no-progress", "--json", str(path))
    assert out.returncode == 0, out.stderr
    results = json.loads(path.read_text())["results"]
    seen = {(r["mode"], r["output"]) for r in results}
    assert {("predictive", "1280x720"), ("paper", "1920x1080"), ("warp", "1280x720")} <= seen
    for r in results:
        assert r["p95_ms"] >= r["p50_ms"] > 0 and r["ratio_to_warp"] > 0
    assert run("bench", "compositor", "--iterations", "1").returncode == 2


def test_bench_codec_writes_its_figures(tmp_path: Path) -> None:
    path = tmp_path / "codec.json"
    args = ["--seconds", "0.5", "--bitrates", "2", "--no-progress", "--json", str(path)]
    out = run("bench", "codec", "--camera", "ptz", "--camera", "omni", "--motion", "pan", *args)
    assert out.returncode == 0, out.stderr
    results = json.loads(path.read_text())["results"]
    assert [(r["camera"], r["motion"], r["codec"], r["bitrate_mbps"]) for r in results] == [
        (camera, "pan", codec, rate)
        for camera in ("ptz", "omni")
        for codec, rate in (("h264", 2.0), ("hevc", 2.0), ("jpeg", None))
    ]
    for r in results:
        assert set(r) == {
            "camera",
            "motion",
            "codec",
            "bitrate_mbps",
            "bytes_per_frame",
            "keyframe_bytes",
            "encode_ms",
            "decode_ms",
            "psnr_db",
            "ssim",
        }
        assert r["bytes_per_frame"] > 0 and r["encode_ms"] > 0 and r["decode_ms"] > 0
        assert r["psnr_db"] > 24 and 0 < r["ssim"] <= 1
    video, jpeg = results[0], results[2]
    assert video["keyframe_bytes"] > video["bytes_per_frame"]  # inter pictures cost a fraction of a keyframe
    assert jpeg["bytes_per_frame"] > 5 * video["bytes_per_frame"]
    # The omni's keyframe has a budget sized to its picture, not 0.1 s of its 2 Mbit/s (25 KB).
    assert results[3]["keyframe_bytes"] > 40_000, results[3]
    # A still omni is refined, then sent as repeats: far fewer bytes a frame than while it moves.
    out = run("bench", "codec", "--camera", "omni", "--motion", "still", *args)
    assert out.returncode == 0, out.stderr
    still = json.loads(path.read_text())["results"][0]
    assert still["motion"] == "still" and still["psnr_db"] > results[3]["psnr_db"], (still, results[3])
    bad = run("bench", "codec", "--bitrates", "500")
    assert bad.returncode == 2 and "--bitrates must be within" in bad.stderr


def test_bench_onboard_prints_camera_and_attitude_figures(tmp_path: Path) -> None:
    path = tmp_path / "onboard.json"
    out = run("bench", "onboard", "--duration", "2", "--no-progress", "--json", str(path))
    assert out.returncode == 0, out.stderr
    figures = json.loads(path.read_text())
    assert set(figures["cameras"]) == {"ptz", "omni"}
    assert figures["cameras"]["ptz"]["resolution"] == "1920x1080"
    for cam in figures["cameras"].values():
        assert cam["fps"] > 0 and cam["encode_ms_p50"] > 0
        # What each simulated camera's render costs, beside one warp of its size from the same run.
        assert cam["render_ms_p50"] > 0 and cam["warp_ms_p50"] > 0
        assert cam["render_per_warp"] == pytest.approx(cam["render_ms_p50"] / cam["warp_ms_p50"], rel=0.02)
    assert figures["attitude_hz"] > 50
    assert "attitude" in out.stdout and "encode ms" in out.stdout and "render/warp" in out.stdout
    assert run("bench", "onboard", "--duration", "0.5").returncode == 2


def test_bench_ground_prints_latency_and_rate(tmp_path: Path) -> None:
    path = tmp_path / "ground.json"
    # A panning gimbal: every frame a new picture, so the ground decodes each (a still one's is reused).
    args = ("--duration", "5", "--size", "640x360", "--pan", "20", "--no-progress", "--json", str(path))
    out = run("bench", "ground", *args)
    assert out.returncode == 0, out.stderr
    figures = json.loads(path.read_text())
    assert figures["composites_per_s"] > 5 and figures["viewer_composites_per_s"] > 5
    assert figures["received_ptz_fps"] > 5
    assert 0 < figures["latency_p50_ms"] <= figures["latency_p95_ms"]
    assert 0 < figures["cpu_percent"] < 200
    by_stage = figures["cpu_percent_by_stage"]
    assert {"ingest", "decode", "compose", "encode", "publish", "other"} <= set(by_stage), by_stage
    assert by_stage["compose"] > 0 and by_stage["decode"] > 0
    assert figures["render_cost_ms"] > 0 and 0 < figures["render_share"] <= 0.5
    assert 0 < figures["compose_p50_ms"] <= figures["render_cost_ms"] * 3  # the compositor is part of it
    assert 0 <= figures["cpu_pressure"] <= 1
    assert "latency_p50_ms" in out.stdout and "render_share" in out.stdout
    bad = run("bench", "ground", "--pan", "500")
    assert bad.returncode == 2 and "--pan must be within 0..120" in bad.stderr
