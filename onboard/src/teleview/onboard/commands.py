"""The onboard component's subcommands: ``onboard``, ``sim-gimbal`` and ``bench onboard``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import TYPE_CHECKING, Any

from teleview.common.cli import (
    Groups,
    UsageError,
    add_config_argument,
    add_network_arguments,
    block_until,
    network,
    wait_for_signal,
)

if TYPE_CHECKING:
    from teleview.common.devices import OnboardConfig
    from teleview.common.rig import RigConfig


def register(groups: Groups) -> None:
    _register_onboard(groups)
    _register_sim_gimbal(groups)
    _register_bench_onboard(groups)


def _register_onboard(groups: Groups) -> None:
    p = groups.command(None, "onboard", "cameras and gimbal of one vehicle, published on Zenoh", run_onboard)
    add_config_argument(p, "onboard")
    add_network_arguments(p)
    p.add_argument("--gimbal", metavar="udp:HOST:PORT", help="use the MAVLink gimbal at this UDP endpoint")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file for the gimbal link")
    p.add_argument(
        "--autopilot",
        metavar="udp:HOST:PORT",
        help="read the vehicle's position from the MAVLink autopilot at this UDP endpoint (its own link)",
    )
    p.add_argument(
        "--wander-m",
        type=float,
        metavar="M",
        help="simulate the vehicle in-process: a hover wander of M metres (1 sigma), and with --sim-plane-m "
        "a rangefinder to the plane (0: it holds still)",
    )
    p.add_argument(
        "--sim-plane-m",
        type=float,
        metavar="M",
        help="simulated cameras only: an inspection plane M metres north of the vehicle's start",
    )
    p.add_argument(
        "--camera-delay",
        type=float,
        metavar="S",
        help="a simulated camera's own latency: each frame is held S seconds before it is published (Δcomp)",
    )
    p.add_argument("--ptz-fps", type=float, metavar="FPS", help="frame rate of a simulated PTZ camera")
    p.add_argument("--omni-fps", type=float, metavar="FPS", help="frame rate of a simulated omni camera")
    p.add_argument(
        "--video-nice",
        type=int,
        metavar="N",
        help="niceness added to the camera threads, 0-19 (default: the config's, 10)",
    )
    p.add_argument(
        "--encoding",
        choices=("jpeg", "h264", "hevc"),
        help="how both cameras' frames are coded (default: the config's; the built-in rig's is h264)",
    )
    p.add_argument(
        "--ptz-encoding",
        choices=("jpeg", "h264", "hevc"),
        help="how the PTZ camera's frames are coded (overrides --encoding for it)",
    )
    p.add_argument(
        "--omni-encoding",
        choices=("jpeg", "h264", "hevc"),
        help="how the omni camera's frames are coded (overrides --encoding for it)",
    )
    p.add_argument(
        "--adapt-to-link",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="fit JPEG quality, size and rate, or the video bitrate, to the ground's reports "
        "(default: the config's, on)",
    )


def _register_sim_gimbal(groups: Groups) -> None:
    g = groups.command(
        None, "sim-gimbal", "a simulated gimbal device speaking MAVLink 2 over UDP", run_sim_gimbal
    )
    g.add_argument(
        "--listen", default="udp:127.0.0.1:14560", metavar="udp:HOST:PORT", help="UDP address to bind"
    )
    g.add_argument(
        "--signing-key", metavar="FILE", help="sign outgoing and refuse unsigned or wrongly signed input"
    )
    g.add_argument("--rate-hz", type=float, default=100.0, help="attitude messages per second")
    g.add_argument("--rate-limit-deg-s", type=float, default=120.0, help="rate limit, degrees per second")
    g.add_argument("--lag-s", type=float, default=0.05, help="actuator time constant, seconds")
    g.add_argument("--imu-noise-deg", type=float, default=0.02, help="IMU noise, degrees (1 sigma)")
    g.add_argument("--pitch-min-deg", type=float, default=-90.0, help="lowest pitch")
    g.add_argument("--pitch-max-deg", type=float, default=30.0, help="highest pitch")
    g.add_argument(
        "--autopilot", action="store_true", help="also send a (level) ATTITUDE_QUATERNION body attitude"
    )
    g.add_argument("--status-s", type=float, default=1.0, metavar="S", help="seconds between status lines")


def _register_bench_onboard(groups: Groups) -> None:
    b = groups.command(
        "bench",
        "onboard",
        "frames per second and encode ms per camera, attitude rate",
        run_bench_onboard,
        group_help="benchmarks that print figures",
    )
    add_config_argument(b)
    b.add_argument("--duration", type=float, default=10.0, metavar="S", help="seconds to measure")
    b.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")


def _rig_for(args: argparse.Namespace) -> RigConfig:
    import msgspec

    from teleview.common.devices import MavlinkGimbal, SimCamera
    from teleview.common.rig import rig_for_command

    rig = rig_for_command(args)
    onboard = rig.onboard
    if getattr(args, "gimbal", None) or getattr(args, "signing_key", None):
        base = onboard.gimbal if isinstance(onboard.gimbal, MavlinkGimbal) else MavlinkGimbal()
        onboard = msgspec.structs.replace(
            onboard,
            gimbal=msgspec.structs.replace(
                base,
                endpoint=args.gimbal or base.endpoint,
                signing_key_file=args.signing_key or base.signing_key_file,
            ),
        )
    onboard = _vehicle_for(args, onboard)
    if getattr(args, "camera_delay", None) is not None:
        if not 0 <= args.camera_delay <= 5:
            raise UsageError(f"--camera-delay must be within 0..5 s, got {args.camera_delay}")
        onboard = msgspec.structs.replace(
            onboard,
            ptz=msgspec.structs.replace(onboard.ptz, delay_s=args.camera_delay)
            if isinstance(onboard.ptz, SimCamera)
            else onboard.ptz,
            omni=msgspec.structs.replace(onboard.omni, delay_s=args.camera_delay)
            if isinstance(onboard.omni, SimCamera)
            else onboard.omni,
        )
    for name in ("ptz", "omni"):
        fps = getattr(args, f"{name}_fps", None)
        cam = getattr(onboard, name)
        if fps is not None and isinstance(cam, SimCamera):
            if not 0 < fps <= 240:
                raise UsageError(f"--{name}-fps must be within 0..240, got {fps}")
            onboard = msgspec.structs.replace(onboard, **{name: msgspec.structs.replace(cam, fps=fps)})
    for name in ("ptz", "omni"):
        encoding = getattr(args, f"{name}_encoding", None) or getattr(args, "encoding", None)
        if encoding is not None:
            cam = msgspec.structs.replace(getattr(onboard, name), encoding=encoding)
            onboard = msgspec.structs.replace(onboard, **{name: cam})
    if getattr(args, "adapt_to_link", None) is not None:
        onboard = msgspec.structs.replace(onboard, adapt_to_link=args.adapt_to_link)
    if getattr(args, "video_nice", None) is not None:
        if not 0 <= args.video_nice <= 19:
            raise UsageError(f"--video-nice must be within 0..19, got {args.video_nice}")
        onboard = msgspec.structs.replace(onboard, video_nice=args.video_nice)
    return msgspec.structs.replace(rig, onboard=onboard)


def _vehicle_for(args: argparse.Namespace, onboard: OnboardConfig) -> OnboardConfig:
    """``--autopilot``, ``--wander-m`` and ``--sim-plane-m`` over the onboard section."""
    import msgspec

    from teleview.common import devices

    if getattr(args, "autopilot", None):
        try:
            devices.parse_udp_endpoint(args.autopilot)
        except ValueError as exc:
            raise UsageError(f"--autopilot: {exc}") from None
        base = (
            onboard.autopilot
            if isinstance(onboard.autopilot, devices.MavlinkAutopilot)
            else devices.MavlinkAutopilot()
        )
        onboard = msgspec.structs.replace(
            onboard, autopilot=msgspec.structs.replace(base, endpoint=args.autopilot)
        )
    if getattr(args, "sim_plane_m", None) is not None:
        if not 0 < args.sim_plane_m <= 200:
            raise UsageError(f"--sim-plane-m must be within 0..200 m, got {args.sim_plane_m}")
        onboard = msgspec.structs.replace(onboard, sim_plane_m=args.sim_plane_m)
    if getattr(args, "wander_m", None) is not None:
        if args.autopilot:
            raise UsageError("--wander-m simulates the autopilot: it cannot go with --autopilot")
        if not 0 <= args.wander_m <= 10:
            raise UsageError(f"--wander-m must be within 0..10 m, got {args.wander_m}")
        sim = devices.SimAutopilot(spread_m=args.wander_m, wander_s=4.0, range_plane_m=onboard.sim_plane_m)
        onboard = msgspec.structs.replace(onboard, autopilot=sim)
    return onboard


def run_onboard(args: argparse.Namespace) -> int:
    from teleview.common.logs import setup_logging
    from teleview.common.session import EndpointError
    from teleview.onboard.autopilot.base import AutopilotError
    from teleview.onboard.gimbal.base import GimbalError
    from teleview.onboard.service import OnboardService

    setup_logging(verbose=args.verbose)
    rig = _rig_for(args)
    stop = wait_for_signal()
    try:
        service = OnboardService(rig, **network(args))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        service.start()
    except (EndpointError, GimbalError, AutopilotError, ValueError) as exc:
        service.close()  # what did start (a session, cameras) ends before the exit
        raise UsageError(str(exc)) from None
    try:
        block_until(stop)
    finally:
        service.close()
    return 0


def run_sim_gimbal(args: argparse.Namespace) -> int:
    import threading

    from teleview.common import lifeline
    from teleview.common.devices import parse_udp_endpoint
    from teleview.onboard.gimbal.mavlink_link import load_signing_key
    from teleview.onboard.gimbal.sim_device import SimGimbalDevice
    from teleview.sim.gimbal_dynamics import GimbalDynamicsConfig

    try:
        listen = parse_udp_endpoint(args.listen)
        key = load_signing_key(args.signing_key) if args.signing_key else None
        dynamics = GimbalDynamicsConfig(
            rate_limit_deg_s=args.rate_limit_deg_s,
            lag_s=args.lag_s,
            imu_noise_deg=args.imu_noise_deg,
            pitch_min_deg=args.pitch_min_deg,
            pitch_max_deg=args.pitch_max_deg,
        )
        device = SimGimbalDevice(
            listen=listen,
            dynamics=dynamics,
            rate_hz=args.rate_hz,
            key=key,
            autopilot=args.autopilot,
            status_s=args.status_s,
        )
    except (ValueError, OSError) as exc:
        raise UsageError(f"sim-gimbal: {exc}") from None
    stop: threading.Event = wait_for_signal()
    host, port = device.link.address
    print(
        f"sim-gimbal: listening on udp:{host}:{port}{' (signed)' if key else ''}", file=sys.stderr, flush=True
    )
    lifeline.notify_ready()
    device.run(stop, lambda line: print(line, file=sys.stderr, flush=True))
    return 0


#: How fast ``bench onboard`` pans the gimbal while it measures.
BENCH_PAN_DEG_S = 10.0


def run_bench_onboard(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from teleview.common.devices import SimCamera
    from teleview.common.logs import setup_logging
    from teleview.onboard.bench_render import render_costs
    from teleview.onboard.service import OnboardService
    from teleview.sim.world import default_world

    if not 2 <= args.duration <= 600:
        raise UsageError(f"--duration must be within 2..600 s, got {args.duration}")
    setup_logging()
    rig = _rig_for(args)
    service = OnboardService(rig)
    service.start()
    try:
        # Warm up until both cameras stream, then measure over the duration.
        for stream in service.streams.values():
            if not stream.first_frame.wait(60):
                state = stream.state
                raise SystemExit(f"teleview: error: camera {stream.name} gave no frame in 60 s ({state})")
        # A panning gimbal, so every PTZ frame is a new picture to render and encode (a still one's
        # picture is rendered once and its JPEG reused).
        service.gimbal.set_rates(BENCH_PAN_DEG_S, 0.0)
        start = {name: s.published for name, s in service.streams.items()}
        att0, t0 = service.attitude_published, time.monotonic()
        for _ in tqdm(
            range(int(args.duration * 10)), desc="bench onboard", disable=args.no_progress, file=sys.stderr
        ):
            time.sleep(0.1)
        elapsed = time.monotonic() - t0
        cameras: dict[str, dict[str, Any]] = {}
        for name, s in service.streams.items():
            st = s.stats()
            cameras[name] = {
                "fps": round((s.published - start[name]) / elapsed, 2),
                "encode_ms_p50": st["encode_ms_p50"],
                "drops": st["drops"],
                "resolution": _resolution(rig, name),
            }
        figures = {
            "duration_s": round(elapsed, 2),
            "cpus": os.cpu_count(),
            "cameras": cameras,
            "attitude_hz": round((service.attitude_published - att0) / elapsed, 1),
        }
    finally:
        service.close()
    sim = [name for name in cameras if isinstance(getattr(rig.onboard, name), SimCamera)]
    if sim:  # what pretending to be each camera costs, beside one warp of its size, measured now
        costs = render_costs(default_world(), rig, zoom_mm=rig.onboard.zoom_mm)
        for name in sim:
            cameras[name].update(costs[name].as_dict())
    _print_onboard_figures(figures)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(figures, fh, indent=2)
        print(f"wrote {os.path.abspath(args.json)}")
    return 0


def _print_onboard_figures(figures: dict[str, Any]) -> None:
    print(
        f"{'camera':<6} {'resolution':>11} {'fps':>7} {'encode ms p50':>14} {'drops':>6}"
        f" {'render cpu ms':>14} {'warp cpu ms':>12} {'render/warp':>12}"
    )
    for name, f in figures["cameras"].items():
        render = (
            f" {f['render_ms_p50']:14.2f} {f['warp_ms_p50']:12.2f} {f['render_per_warp']:12.2f}"
            if "render_ms_p50" in f
            else ""
        )
        figures_line = f"{f['fps']:7.2f} {f['encode_ms_p50']:14.2f} {f['drops']:6d}"
        print(f"{name:<6} {f['resolution']:>11} {figures_line}{render}")
    print(f"attitude {figures['attitude_hz']} Hz")


def _resolution(rig: RigConfig, name: str) -> str:
    if name == "ptz":
        return f"{rig.ptz.width}x{rig.ptz.height}"
    omni = rig.omni.camera()
    return f"{omni.width}x{omni.height}"
