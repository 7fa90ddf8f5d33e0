"""The page's own mathematics (``static/predict.js``, ``static/geometry.js``, run by Node.js) against the
ground's: the stick's shaping, the first-order response to a rate command the page carries the view
along (``Commanded.rotation``), the rotation it draws at (``AttitudeHistory.lookup`` past its newest
sample), the intrinsics at another size and which PTZ edges show."""

from __future__ import annotations

import json
import shutil
import subprocess
from importlib import resources

import numpy as np
import pytest

from teleview.common.cameras import scale_intrinsics
from teleview.common.geometry import (
    optical_rotation,
    quat_conjugate,
    quat_from_rotvec,
    quat_multiply,
    quat_to_matrix,
    rotvec_from_quat,
)
from teleview.ground.history import AttitudeHistory, Commanded
from teleview.ground.predict import ptz_homography, visible_edges
from teleview.operator.stick import shape_input

STATIC = resources.files("teleview.operator").joinpath("static")
NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None, reason="make test installs Node.js (make node)")


def run_js(body: str, args: object) -> object:
    """``body`` as an ES module in Node.js beside the page's modules, ``args`` in, its ``out`` printed."""
    script = f"""
import * as predict from "{STATIC.joinpath("predict.js")}";
import * as geometry from "{STATIC.joinpath("geometry.js")}";
const args = JSON.parse(process.argv[1]);
let out;
{body}
console.log(JSON.stringify(out));
"""
    done = subprocess.run(
        [str(NODE), "--input-type=module", "-e", script, json.dumps(args)],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    return json.loads(done.stdout)


def test_the_stick_is_shaped_as_the_server_shapes_it() -> None:
    values = [-1.2, -1.0, -0.5, -0.08, -0.05, 0.0, 0.03, 0.1, 0.3, 0.77, 1.0, 5.0]
    got = run_js("out = args.map((v) => predict.shapeInput(v));", values)
    assert got == pytest.approx([shape_input(v) for v in values], abs=1e-12)


def test_a_command_turns_the_view_as_the_grounds_feed_forward_does() -> None:
    rng = np.random.default_rng(3)
    cases = []
    for _ in range(20):
        q = quat_from_rotvec(rng.normal(0, 0.6, 3))
        rate = rng.normal(0, 0.3, 3)
        c = Commanded(
            t_ns=int(rng.integers(0, 50_000_000)),
            yaw_deg_s=float(rng.uniform(-60, 60)),
            pitch_deg_s=float(rng.uniform(-60, 60)),
            lag_s=0.08,
            hold_ns=500_000_000,
        )
        t, end = 10_000_000, int(rng.integers(0, 80_000_000))
        cases.append(((q.tolist(), rate.tolist(), c, t, end), c.rotation(q, rate, t, end)))
    args = [
        {
            "q": q,
            "rate": r,
            "command": {"yaw": c.yaw_deg_s, "pitch": c.pitch_deg_s, "sinceNs": c.t_ns},
            "t": t,
            "end": end,
        }
        for (q, r, c, t, end), _ in cases
    ]
    got = run_js(
        "out = args.map((a) => predict.commandedRotation(a.command, 0.08, a.q, a.rate, a.t, a.end));", args
    )
    assert np.allclose(np.array(got), np.array([want for _, want in cases]), atol=1e-12)


def test_the_page_draws_at_the_rotation_the_history_predicts_past_its_newest_sample() -> None:
    """The pose at t with the ground's command, carried 12 ms on: the history's own lookup then."""
    history = AttitudeHistory()
    q0 = quat_from_rotvec([0.0, 0.1, 0.4])
    rate = np.array([0.0, 0.02, 0.3])
    history.add(0, q0, rate)
    c = Commanded(t_ns=0, yaw_deg_s=40.0, pitch_deg_s=-10.0, lag_s=0.05, hold_ns=500_000_000)
    history.command(c)
    pose_ns, draw_ns = 20_000_000, 32_000_000
    at_pose = history.lookup(pose_ns).q
    rate_there = (quat_multiply_rotvec(history.lookup(pose_ns + 5_000_000).q, at_pose)) / 0.005
    want = optical_rotation(history.lookup(draw_ns).q)
    pose = {
        "t_ns": pose_ns,
        "q": at_pose.tolist(),
        "rate": rate_there.tolist(),
        "command": [40.0, -10.0],
        "command_ns": 0,
        "gain": [1, 1, 1],
        "delay_s": 0,
        "clamped": False,
    }
    response = {"feed_forward": True, "lag_s": 0.05, "rate_limit_deg_s": 90, "hold_ns": 500_000_000}
    got = run_js(
        "out = predict.displayRotation(args.pose, args.response, null, args.now, 16.7e6);",
        {"pose": pose, "response": response, "now": draw_ns},
    )
    assert got["follows"] == "ground" and got["aheadNs"] == draw_ns - pose_ns
    assert np.allclose(
        np.array(got["rotation"]).reshape(3, 3), want, atol=2e-4
    )  # the rate, measured over 5 ms
    # Beyond one refresh it goes no further.
    late = run_js(
        "out = predict.displayRotation(args.pose, args.response, null, args.now, 16.7e6);",
        {"pose": pose, "response": response, "now": pose_ns + 500_000_000},
    )
    assert late["aheadNs"] == pytest.approx(16.7e6)


def quat_multiply_rotvec(qb: np.ndarray, qa: np.ndarray) -> np.ndarray:
    """The rotation vector that turns ``qa`` into ``qb``."""
    return np.asarray(rotvec_from_quat(quat_multiply(qb, quat_conjugate(qa))))


def test_the_intrinsics_homography_and_edges_are_the_grounds() -> None:
    k = np.array([[1371.4, 0.0, 959.5], [0.0, 1371.4, 539.5], [0.0, 0.0, 1.0]])
    r_display = optical_rotation(quat_from_rotvec([0.0, 0.05, 0.3]))
    r_capture = optical_rotation(quat_from_rotvec([0.0, 0.0, 0.1]))
    k_out = scale_intrinsics(k, 1280 / 1920, 720 / 1080)
    g = ptz_homography(k_out, r_display, r_capture, k)
    got = run_js(
        "out = {k: geometry.scaleIntrinsics(args.k, 1280 / 1920, 720 / 1080),"
        " g: geometry.ptzHomography(args.kOut, args.rd, args.rc, args.k),"
        " edges: geometry.visibleEdges(args.g, [1920, 1080], [1280, 720]),"
        " q: geometry.quatToMatrix(args.q)};",
        {
            "k": k.ravel().tolist(),
            "kOut": k_out.ravel().tolist(),
            "rd": r_display.ravel().tolist(),
            "rc": r_capture.ravel().tolist(),
            "g": g.ravel().tolist(),
            "q": [0.9, 0.1, -0.3, 0.3],
        },
    )
    assert np.allclose(np.array(got["k"]).reshape(3, 3), k_out)
    assert np.allclose(np.array(got["g"]).reshape(3, 3), g)
    assert got["edges"] == visible_edges(g, (1920, 1080), (1280, 720)).tolist()
    q = np.array([0.9, 0.1, -0.3, 0.3])
    assert np.allclose(np.array(got["q"]).reshape(3, 3), quat_to_matrix(q))  # as given (not normalised)
