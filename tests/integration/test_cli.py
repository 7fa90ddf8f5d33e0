"""The ``teleview`` command as a user runs it: real processes, real files, exit codes and output."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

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


Row = dict[str, Any]


@pytest.fixture(scope="module")
def eval_rows(tmp_path_factory: pytest.TempPathFactory) -> list[Row]:
    """One run of the acceptance subset: tau = 1.0 s at 30 °/s, the zoom cases, the ±40° yaw offsets,
    and the translation cases."""
    path = tmp_path_factory.mktemp("eval") / "scores.json"
    out = run("eval", "prediction", "--delays", "1.0", "--rates", "30", "--json", str(path))
    assert out.returncode == 0, out.stderr
    assert "eval prediction" in out.stderr  # the progress bar
    assert "predictive" in out.stdout and "yaw+40" in out.stdout and "pan+drift" in out.stdout
    rows: list[Row] = json.loads(path.read_text())["cases"]
    keys = {"mode", "delay_s", "rate_deg_s", "case", "psnr_db", "ssim", "valid_fraction"}
    keys |= {"speed_m_s", "plane_m", "depth_error", "trials"}
    assert all(set(c) == keys for c in rows)
    return rows


@pytest.fixture(scope="module")
def acceptance(eval_rows: list[Row]) -> dict[tuple[str, str, float, float], dict[str, float]]:
    """Today's cases (a hovering vehicle), by case, mode, delay and rate."""
    return {
        (c["case"], c["mode"], c["delay_s"], c["rate_deg_s"]): c for c in eval_rows if c["speed_m_s"] == 0
    }


def translation(rows: list[Row], case: str, mode: str, speed: float, plane: float) -> Row:
    """The one row of a translation case."""
    found = [
        c for c in rows if (c["case"], c["mode"], c["speed_m_s"], c["plane_m"]) == (case, mode, speed, plane)
    ]
    assert len(found) == 1, (case, mode, speed, plane, found)
    return found[0]


def test_translation_is_predicted_through_the_plane(eval_rows: list[Row]) -> None:
    """Issue 31: τ = 1 s, 0.5 m/s of lateral drift, the plane at 6 m: the prediction through the plane
    beats the rotation alone by 6 dB and reaches 28 dB; at 3 m it beats it by 6 dB; every translation
    case is scored rotation-only beside it."""
    for plane in (3.0, 6.0):
        pred = translation(eval_rows, "drift", "predictive", 0.5, plane)
        rotation = translation(eval_rows, "drift", "predictive-rotation-only", 0.5, plane)
        print(
            f"drift 0.5 m/s, plane {plane} m: {pred['psnr_db']:.2f} dB,",
            f"rotation only {rotation['psnr_db']:.2f}",
        )
        assert pred["psnr_db"] >= rotation["psnr_db"] + 6.0
        assert pred["delay_s"] == 1.0
        if plane == 6.0:
            assert pred["psnr_db"] >= 28.0
    moving = [c for c in eval_rows if c["speed_m_s"] != 0]
    assert {"drift", "approach", "pan+drift"} <= {c["case"] for c in moving}
    for c in moving:
        if c["mode"] == "predictive":
            translation(eval_rows, c["case"], "predictive-rotation-only", c["speed_m_s"], c["plane_m"])
        assert c["plane_m"] in (3.0, 6.0)
    assert all(c["plane_m"] is None for c in eval_rows if c["speed_m_s"] == 0)  # no --plane-distance


def test_a_lying_rangefinder_costs_little(eval_rows: list[Row]) -> None:
    """A rangefinder 10 % off either way costs at most 3 dB at 6 m, 0.5 m/s, τ = 1 s: the ground
    measures the plane by the PTZ's own motion; taken as it reads, the lie costs far more."""
    truthful = translation(eval_rows, "drift-range+0%", "predictive", 0.5, 6.0)
    for lie in ("+10%", "-10%"):
        refined = translation(eval_rows, f"drift-range{lie}", "predictive", 0.5, 6.0)
        as_read = translation(eval_rows, f"drift-range{lie}", "predictive-rangefinder-only", 0.5, 6.0)
        print(
            f"range {lie}: {refined['psnr_db']:.2f} dB ({truthful['psnr_db']:.2f} truthful),",
            f"as read {as_read['psnr_db']:.2f}",
        )
        assert refined["psnr_db"] >= truthful["psnr_db"] - 3.0
        assert as_read["psnr_db"] < refined["psnr_db"] - 3.0  # the measuring is what holds it
        assert refined["trials"] >= 3


def test_todays_cases_are_scored_as_without_the_translation_cases(
    acceptance: dict[tuple[str, str, float, float], Row], tmp_path: Path
) -> None:
    """With no drift, every case and mode scores as the rotation-only eval does (within 0.2 dB: here,
    exactly; the moving cases' noise is drawn from a stream of their own)."""
    path = tmp_path / "still.json"
    out = run(
        "eval",
        "prediction",
        "--delays",
        "1.0",
        "--rates",
        "30",
        "--no-translation",
        "--no-progress",
        "--json",
        str(path),
    )
    assert out.returncode == 0, out.stderr
    still = json.loads(path.read_text())["cases"]
    assert still and all(c["speed_m_s"] == 0 for c in still)
    for c in still:
        with_translation = acceptance[(c["case"], c["mode"], c["delay_s"], c["rate_deg_s"])]
        assert abs(with_translation["psnr_db"] - c["psnr_db"]) <= 0.2, (c, with_translation)
    assert len(still) == len(acceptance)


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
        "--no-translation",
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
    position = run("eval", "prediction", "--position-noise-m", "-0.1", "--no-progress")
    assert position.returncode == 2 and "--position-noise-m must be within" in position.stderr
    noise = run("eval", "prediction", "--imu-noise-deg", "-1", "--no-progress")
    assert noise.returncode == 2 and "imu_noise_deg must be >= 0" in noise.stderr


def test_bench_compositor_writes_its_figures(tmp_path: Path) -> None:
    path = tmp_path / "bench.json"
    out = run("bench", "compositor", "--iterations", "5", "--no-progress", "--json", str(path))
    assert out.returncode == 0, out.stderr
    results = json.loads(path.read_text())["results"]
    seen = {(r["mode"], r["output"]) for r in results}
    assert {("predictive", "1280x720"), ("paper", "1920x1080"), ("warp", "1280x720")} <= seen
    assert ("predictive-translation", "1280x720") in seen  # issue 31: through the plane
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
