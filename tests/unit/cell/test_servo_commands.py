"""The servo cell's commands as a user runs them: a snapshot of the simulated cell, teaching from it (one
side-by-side pair, several, or two files), and the errors that name the bad input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from teleview.cell.vision import Taught
from teleview.harness.processes import run_teleview

GOAL = "0.3,0.1,0.4,0,0,0"


teleview = run_teleview


def test_snapshot_then_teach_from_pairs(tmp_path: Path) -> None:
    pairs = [tmp_path / f"pair{i}.png" for i in range(2)]
    for pair in pairs:
        out = teleview("stereo", "snapshot", "--pose", GOAL, "--out", str(pair))
        assert out.returncode == 0, out.stderr
        assert "1280x960 x2" in out.stdout
    image = cv2.imread(str(pairs[0]))
    assert image is not None and image.shape == (960, 2560, 3)
    teach = tmp_path / "teach.yaml"
    out = teleview(
        "servo",
        "teach",
        *map(str, pairs),
        "--side-by-side",
        "--at",
        "640,480",
        "--tcp",
        GOAL,
        "--out",
        str(teach),
    )
    assert out.returncode == 0, out.stderr
    assert "points from 2 pair(s)" in out.stdout
    taught = Taught.load(teach)
    assert taught.desired_points is not None and taught.desired_tcp is not None
    assert np.allclose(taught.desired_tcp, [0.3, 0.1, 0.4, 0, 0, 0])
    assert taught.image_size == (1280, 960)
    # The centroid is on the line of sight, 400 mm ahead; the other two 20 mm along the target's axes.
    g, p1, p2 = taught.desired_points
    assert abs(g[2] - 0.4) < 0.002 and np.linalg.norm(g[:2]) < 0.002
    assert abs(np.linalg.norm(p1 - g) - 0.02) < 1e-6 and abs(np.linalg.norm(p2 - g) - 0.02) < 1e-6
    # The same pair as two files.
    left, right = tmp_path / "left.png", tmp_path / "right.png"
    cv2.imwrite(str(left), image[:, :1280])
    cv2.imwrite(str(right), image[:, 1280:])
    two = tmp_path / "two.yaml"
    out = teleview("servo", "teach", str(left), "--right", str(right), "--at", "640,480", "--out", str(two))
    assert out.returncode == 0, out.stderr
    body = yaml.safe_load(two.read_text())
    assert "desired_tcp" not in body and np.allclose(body["desired_points"], taught.desired_points, atol=5e-4)


def test_bad_input_is_named(tmp_path: Path) -> None:
    pair = tmp_path / "pair.png"
    assert teleview("stereo", "snapshot", "--out", str(pair)).returncode == 0
    out = tmp_path / "t.yaml"
    cases = [
        (
            (
                "servo",
                "teach",
                str(pair),
                "--side-by-side",
                "--right",
                str(pair),
                "--at",
                "1,1",
                "--out",
                str(out),
            ),
            "--right goes with one left IMAGE",
        ),
        (("servo", "teach", str(pair), str(pair), "--at", "1,1", "--out", str(out)), "give --side-by-side"),
        (
            (
                "servo",
                "teach",
                str(pair),
                "--side-by-side",
                "--at",
                "640,480",
                "--points",
                "0,0,1;0,1,1;1,0,1",
                "--out",
                str(out),
            ),
            "--points goes with a single image",
        ),
        (
            ("servo", "teach", str(tmp_path / "no.png"), "--at", "1,1", "--out", str(out)),
            "no.png does not exist",
        ),
        (("servo", "--teach", str(tmp_path / "no.yaml")), "no.yaml: cannot read"),
        (("servo",), "--vision stereo needs --teach"),
        (("stereo", "source", "--camera", "v4l2:/dev/video-teleview-missing"), "does not exist"),
        (
            ("stereo", "source", "--camera", "usb"),
            "argument --camera: 'usb': sim, v4l2:DEV or v4l2:LEFT,RIGHT",
        ),
        (("stereo", "source", "--camera", "v4l2:a,b,c"), "argument --camera: 'v4l2:a,b,c': sim, v4l2:DEV"),
        (("stereo", "snapshot", "--out", str(tmp_path / "pair.unknown")), "cannot write"),
    ]
    for args, message in cases:
        done = teleview(*args)
        assert done.returncode == 2 and message in done.stderr, (args, done.stderr)
    assert not out.exists()


def test_bench_servo_vision_prints_time_and_error() -> None:
    done = teleview("bench", "servo-vision", "--pairs", "4")
    assert done.returncode == 0, done.stderr
    assert "4 of 4 pairs gave a pose" in done.stdout
    rows = {line[:22].strip(): line[22:].split() for line in done.stdout.splitlines()[2:]}
    assert set(rows) == {"JPEG decode, ms", "measure, ms", "position error, mm", "rotation error, deg"}
    assert float(rows["position error, mm"][1]) < 4.0 and float(rows["rotation error, deg"][1]) < 0.4
    assert "pairs" in done.stderr  # the progress bar
    bad = teleview("bench", "servo-vision", "--pairs", "0")
    assert bad.returncode == 2 and "--pairs must be at least 1" in bad.stderr
