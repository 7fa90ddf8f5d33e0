"""The ground's offline subcommands: ``eval prediction``, ``bench compositor``, ``bench codec`` and
``bench ground``."""

from __future__ import annotations

import argparse
import os

from teleview.common.cli import Groups, UsageError, add_config_argument, size_argument

EVAL_HELP = "offline evaluations on the simulated rig"
BENCH_HELP = "benchmarks that print figures"


def register(groups: Groups) -> None:
    _register_eval(groups)
    _register_benches(groups)


def _register_eval(groups: Groups) -> None:
    p = groups.command(
        "eval",
        "prediction",
        "score every compositor mode against the true PTZ view at display time",
        run_eval_prediction,
        group_help=EVAL_HELP,
    )
    add_config_argument(p)
    p.add_argument(
        "--truth",
        metavar="FILE",
        help="the rig the cameras really are (rendered), --config being a calibration of it (default: "
        "--config itself)",
    )
    p.add_argument("--json", metavar="FILE", help="also write the scores as JSON to FILE")
    p.add_argument("--scene-image", metavar="PATH", help="use this picture as the world texture (panorama)")
    p.add_argument("--plane-distance", metavar="M", type=float, help="put an inspection plane M metres ahead")
    p.add_argument("--size", type=size_argument, default=(960, 540), metavar="WxH", help="composite size")
    p.add_argument(
        "--delays", type=float, nargs="+", metavar="S", help="delays in seconds (default 0.1 0.5 1.0 1.5)"
    )
    p.add_argument("--rates", type=float, nargs="+", metavar="DEG_S", help="gimbal rates (default 10 30 60)")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulated IMU noise")
    p.add_argument("--imu-noise-deg", type=float, default=0.02, help="gimbal IMU noise, degrees (1 sigma)")
    p.add_argument(
        "--lag-s",
        type=float,
        default=0.05,
        help="the gimbal's actuator time constant, seconds (as sim-gimbal --lag-s)",
    )
    p.add_argument(
        "--rate-limit-deg-s", type=float, default=120.0, help="gimbal rate limit, degrees per second"
    )
    p.add_argument(
        "--position-noise-m",
        type=float,
        default=0.002,
        metavar="M",
        help="the autopilot's local position noise, metres (1 sigma; default 0.002)",
    )
    p.add_argument(
        "--no-translation",
        action="store_true",
        help="leave out the translation cases (drift, approach, pan+drift, the rangefinder's depth errors)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _register_bench_codec(groups: Groups) -> None:
    bv = groups.command(
        "bench",
        "codec",
        "H.264, H.265 and JPEG on the simulated PTZ and omni, still and during a 30 deg/s pan, with each "
        "camera's coding settings: bytes, ms, PSNR, SSIM",
        run_bench_codec,
        group_help=BENCH_HELP,
    )
    add_config_argument(bv)
    bv.add_argument(
        "--seconds",
        type=float,
        default=4.0,
        metavar="S",
        help="seconds of each motion coded (at each camera's rate)",
    )
    bv.add_argument(
        "--camera",
        action="append",
        choices=("ptz", "omni"),
        help="a camera to code (repeatable; default: both)",
    )
    bv.add_argument(
        "--motion",
        action="append",
        choices=("pan", "still"),
        help="a motion to code (repeatable; default: both)",
    )
    bv.add_argument(
        "--bitrates",
        type=float,
        nargs="+",
        default=[1.0, 2.0, 4.0],
        metavar="MBPS",
        help="video bitrates to code at, Mbit/s",
    )
    bv.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE")
    bv.add_argument("--no-progress", action="store_true", help="no progress bar")


def _register_benches(groups: Groups) -> None:
    b = groups.command(
        "bench",
        "compositor",
        "time predictive and paper composites against one plain warpPerspective",
        run_bench_compositor,
        group_help=BENCH_HELP,
    )
    _register_bench_codec(groups)
    bg = groups.command(
        "bench",
        "ground",
        "attitude-to-composite latency, composite rate and CPU of the ground service",
        run_bench_ground,
        group_help=BENCH_HELP,
    )
    bg.add_argument("--duration", type=float, default=60.0, metavar="S", help="seconds to measure")
    bg.add_argument("--size", type=size_argument, default=(1280, 720), metavar="WxH", help="composite size")
    bg.add_argument(
        "--pan",
        type=float,
        default=0.0,
        metavar="DEG_S",
        help="pan the gimbal at this rate while measuring, so every frame is a new picture to render, "
        "encode and decode (default: a still gimbal, whose picture the simulator renders once)",
    )
    bg.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE")
    bg.add_argument("--no-progress", action="store_true", help="no progress bar")

    b.add_argument("--iterations", type=int, default=200, help="composites timed per mode and output size")
    b.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")


def _check_eval_arguments(args: argparse.Namespace) -> None:
    if args.plane_distance is not None and not args.plane_distance > 0:
        raise UsageError(f"--plane-distance must be positive, got {args.plane_distance}")
    for name in ("delays", "rates"):
        values = getattr(args, name) or []
        if any(not v > 0 for v in values):
            raise UsageError(f"--{name} must be positive numbers, got {values}")
    if not 0 <= args.position_noise_m <= 1:
        raise UsageError(f"--position-noise-m must be within 0..1 m, got {args.position_noise_m}")


def run_eval_prediction(args: argparse.Namespace) -> int:
    from teleview.common.rig import load_rig
    from teleview.ground import eval_prediction as ev
    from teleview.ground.predict import InspectionPlane
    from teleview.sim.gimbal_dynamics import GimbalDynamicsConfig
    from teleview.sim.world import default_world, load_texture

    rig = load_rig(args.config)
    truth = load_rig(args.truth) if args.truth else None
    _check_eval_arguments(args)
    try:
        texture = load_texture(args.scene_image) if args.scene_image else None
    except ValueError as exc:
        raise UsageError(f"--scene-image: {exc}") from None
    try:
        dynamics = GimbalDynamicsConfig(
            rate_limit_deg_s=args.rate_limit_deg_s, lag_s=args.lag_s, imu_noise_deg=args.imu_noise_deg
        )
    except ValueError as exc:
        raise UsageError(f"gimbal dynamics: {exc}") from None
    world = default_world(texture=texture, plane_distance_m=args.plane_distance)
    plane = InspectionPlane(distance_m=args.plane_distance) if args.plane_distance else None
    cases = ev.standard_cases(tuple(args.delays or ev.DELAYS_S), tuple(args.rates or ev.RATES_DEG_S))
    if not args.no_translation:
        delays = args.delays or ev.DELAYS_S
        cases += ev.translation_cases(1.0 if 1.0 in delays else delays[0])
    scores = ev.evaluate(
        rig=rig,
        truth=truth,
        world=world,
        cases=cases,
        size=args.size,
        plane=plane,
        dynamics=dynamics,
        seed=args.seed,
        position_noise_m=args.position_noise_m,
        progress=not args.no_progress,
    )
    print(ev.format_table(scores))
    if args.json:
        settings = {
            "truth": args.truth,
            "output": list(args.size),
            "scene": args.scene_image or "built-in",
            "plane_distance_m": args.plane_distance,
            "seed": args.seed,
            "position_noise_m": args.position_noise_m,
            "velocity_noise_m_s": ev.VELOCITY_NOISE_M_S,
            "gimbal": {
                "rate_limit_deg_s": args.rate_limit_deg_s,
                "lag_s": args.lag_s,
                "imu_noise_deg": args.imu_noise_deg,
            },
        }
        ev.write_json(args.json, scores, settings)
        print(f"wrote {os.path.abspath(args.json)}")
    return 0


def run_bench_codec(args: argparse.Namespace) -> int:
    import json

    from teleview.common.rig import load_rig
    from teleview.ground import bench_codec as bv

    if not 0.5 <= args.seconds <= 60:
        raise UsageError(f"--seconds must be within 0.5..60, got {args.seconds}")
    if any(not 0.05 <= b <= 100 for b in args.bitrates):
        raise UsageError(f"--bitrates must be within 0.05..100 Mbit/s, got {args.bitrates}")
    rig = load_rig(args.config)
    results = bv.run_bench(
        seconds=args.seconds,
        rig=rig,
        bitrates=args.bitrates,
        cameras=args.camera or bv.CAMERAS,
        motions=args.motion or bv.MOTIONS,
        progress=not args.no_progress,
    )
    print(bv.format_results(results))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(bv.as_json(results), fh, indent=2)
        print(f"wrote {os.path.abspath(args.json)}")
    return 0


def run_bench_compositor(args: argparse.Namespace) -> int:
    import cv2

    from teleview.ground import bench_compositor as bc

    if args.iterations < 5:
        raise UsageError(f"--iterations must be at least 5, got {args.iterations}")
    results = bc.run_bench(iterations=args.iterations, progress=not args.no_progress)
    print(bc.format_results(results))
    if args.json:
        settings = {
            "iterations": args.iterations,
            "opencv_threads": cv2.getNumThreads(),
            "cpus": os.cpu_count(),
        }
        bc.write_json(args.json, results, settings)
        print(f"wrote {os.path.abspath(args.json)}")
    return 0


def run_bench_ground(args: argparse.Namespace) -> int:
    import json
    from dataclasses import asdict

    from teleview.common.logs import setup_logging
    from teleview.ground.bench_ground import run_bench

    if not 5 <= args.duration <= 3600:
        raise UsageError(f"--duration must be within 5..3600 s, got {args.duration}")
    if not 0 <= args.pan <= 120:
        raise UsageError(f"--pan must be within 0..120 deg/s (the rig's limit), got {args.pan}")
    setup_logging()
    figures = run_bench(
        duration_s=args.duration, size=args.size, pan_deg_s=args.pan, progress=not args.no_progress
    )
    for name, value in asdict(figures).items():
        print(f"{name:<20} {value}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(asdict(figures), fh, indent=2)
        print(f"wrote {os.path.abspath(args.json)}")
    return 0
