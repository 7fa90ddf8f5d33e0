"""The demo's subcommands: ``demo`` (every component on simulated hardware, on this machine), ``bench
demo`` and ``bench motion-to-photon`` (the demo's processes measured from a headless browser)."""

from __future__ import annotations

import argparse
import sys

from teleview.common.cli import (
    Groups,
    UsageError,
    add_config_argument,
    size_text,
    wait_for_signal,
    within,
)
from teleview.common.netem import PROFILES
from teleview.operator.commands import host_port


def register(groups: Groups) -> None:
    _register_demo(groups)
    _register_bench_demo(groups)
    _register_bench_motion_to_photon(groups)
    _register_bench_tls(groups)
    _register_bench_fidelity(groups)


def _register_demo(groups: Groups) -> None:
    d = groups.command(None, "demo", "the whole system on simulated hardware, on this machine", run_demo)
    add_config_argument(d)
    d.add_argument(
        "--delay", type=float, default=0.0, metavar="S", help="display delay (seed 000's condition)"
    )
    d.add_argument("--http", default="127.0.0.1:8080", metavar="HOST:PORT", help="where to serve the page")
    d.add_argument(
        "--zenoh-port",
        type=int,
        default=7447,
        metavar="PORT",
        help="first of three loopback TCP ports for Zenoh (onboard, ground, operator)",
    )
    d.add_argument(
        "--gimbal-port", type=int, default=14560, metavar="PORT", help="UDP port of the simulated gimbal"
    )
    d.add_argument("--size", type=size_text, default="960x540", metavar="WxH", help="composite size")
    d.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="display rate of the ground")
    d.add_argument(
        "--ptz-fps", type=float, default=25.0, metavar="FPS", help="simulated PTZ camera rate (1920x1080)"
    )
    d.add_argument("--omni-fps", type=float, default=10.0, metavar="FPS", help="simulated omni camera rate")
    d.add_argument(
        "--servo",
        action="store_true",
        help="also run the simulated servo cell: teach from a pair at the goal (into out/demo-servo/), then "
        "teleview servo on the simulated stereo camera, 2.5 s dead time",
    )
    d.add_argument(
        "--servo-dir",
        default="out/demo-servo",
        metavar="DIR",
        help="with --servo: where the teaching pair and teach file go",
    )
    d.add_argument(
        "--wander-m",
        type=float,
        default=0.05,
        metavar="M",
        help="the simulated vehicle's hover wander, metres (1 sigma; 0: it holds still), which the ground "
        "predicts through (default 0.05)",
    )
    d.add_argument(
        "--plane-m",
        type=float,
        default=6.0,
        metavar="M",
        help="the inspection surface's distance ahead of the vehicle, metres, which its rangefinder reads "
        "(default 6)",
    )
    d.add_argument(
        "--operator-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="a Zenoh endpoint the operator also listens on, so that a recorder or a benchmark connecting "
        "there hears its gimbal commands (repeatable)",
    )


def _register_bench_demo(groups: Groups) -> None:
    b = groups.command(
        "bench",
        "demo",
        "the demo's processes and a headless browser: content age by stage, composites and paints per "
        "second, CPU per process",
        run_bench_demo,
    )
    b.add_argument("--duration", type=float, default=30.0, metavar="S", help="seconds to measure")
    b.add_argument("--delay", type=float, default=0.0, metavar="S", help="the demo's display delay")
    b.add_argument("--size", type=size_text, default="960x540", metavar="WxH", help="composite size")
    b.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="the demo's display rate")
    b.add_argument("--no-browser", action="store_true", help="no headless Chromium (no paint figures)")
    b.add_argument(
        "--path",
        choices=("page", "server", "both"),
        default="both",
        help="then measure the page composing the view itself (page), the ground's composites (server), or "
        "both, one after the other in the same browser (default: both)",
    )
    b.add_argument(
        "--viewers",
        type=int,
        default=0,
        metavar="N",
        help="then the ground's CPU with no page, and with N pages composing the view themselves",
    )
    b.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE")


def _register_bench_tls(groups: Groups) -> None:
    t = groups.command(
        "bench",
        "tls",
        "attitude and frame age through a router over TLS with mutual authentication against plain TCP, "
        "in interleaved rounds",
        run_bench_tls,
    )
    t.add_argument("--seconds", type=float, default=10.0, metavar="S", help="seconds measured per round")
    t.add_argument("--rounds", type=int, default=2, metavar="N", help="rounds per link (alternating)")
    t.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE")


def _register_bench_fidelity(groups: Groups) -> None:
    f = groups.command(
        "bench",
        "fidelity",
        "onboard and ground as processes through a network profile, the gimbal still, panning at 30 °/s "
        "and stepping at each display delay: every published view scored against the simulator's truth, "
        "in the PTZ footprint, the omni fill and the seam, beside its offline twin (no codecs, no link)",
        run_bench_fidelity,
    )
    f.add_argument(
        "--profile",
        action="append",
        metavar="NAME",
        help="a network profile between drone and ground (repeatable; default: wifi-good): "
        + ", ".join(PROFILES),
    )
    f.add_argument("--duration", type=float, default=6.0, metavar="S", help="seconds of each motion")
    f.add_argument(
        "--delay",
        type=float,
        action="append",
        metavar="S",
        help="a display delay to run the motions at (repeatable; default: 0 and 1.0)",
    )
    f.add_argument("--size", type=size_text, default="960x540", metavar="WxH", help="composite size")
    f.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="the ground's display rate")
    f.add_argument(
        "--onboard-config",
        metavar="FILE",
        help="the onboard service's --config (the cameras' coding, to compare settings); also the rig scored",
    )
    f.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE")


def run_bench_fidelity(args: argparse.Namespace) -> int:
    from teleview.demo.bench_fidelity import Script
    from teleview.demo.fidelity_report import main

    profiles = args.profile or ["wifi-good"]
    for name in profiles:
        if name not in PROFILES:
            raise UsageError(f"--profile: unknown profile {name!r}: one of {', '.join(PROFILES)}")
    delays = tuple(args.delay if args.delay is not None else [0.0, 1.0])
    for delay in delays:
        within("--delay", delay, 0, 10, "s")
    within("--duration", args.duration, 2, 120, "s")
    within("--rate", args.rate, 1, 240, "Hz")
    return main(
        profiles=profiles,
        script=Script(motion_s=args.duration, delays_s=delays),
        size=args.size,
        rate_hz=args.rate,
        onboard_config=args.onboard_config,
        json_path=args.json,
    )


def run_bench_tls(args: argparse.Namespace) -> int:
    from teleview.demo import bench_tls

    if not 0 < args.seconds <= 600:
        raise UsageError(f"--seconds must be within (0, 600], got {args.seconds}")
    if not 1 <= args.rounds <= 20:
        raise UsageError(f"--rounds must be within 1..20, got {args.rounds}")
    return bench_tls.run(args.seconds, args.rounds, args.json)


def _register_bench_motion_to_photon(groups: Groups) -> None:
    m = groups.command(
        "bench",
        "motion-to-photon",
        "the demo's processes and a headless browser: scripted key presses, the time from the page's key "
        "event to the page painting a view that shows it, by stage, with and without a display delay",
        run_bench_motion,
    )
    m.add_argument("--presses", type=int, default=30, metavar="N", help="key presses per view and delay")
    m.add_argument(
        "--delay",
        type=float,
        action="append",
        metavar="S",
        help="a display delay to run with (repeatable; default: 0 and 1.0); with a delay the delayed view "
        "is measured as well",
    )
    m.add_argument("--hold", type=float, default=0.3, metavar="S", help="how long each key is held")
    m.add_argument("--size", type=size_text, default="960x540", metavar="WxH", help="composite size")
    m.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="the demo's display rate")
    m.add_argument(
        "--path",
        choices=("page", "server", "both"),
        default="both",
        help="presses on a page that composes the view itself (page), on the ground's composites (server), "
        "or both, in the same demo run (default: both)",
    )
    m.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE")


PATHS_OF = {"page": ("page",), "server": ("server",), "both": ("page", "server")}


def run_bench_demo(args: argparse.Namespace) -> int:
    import json
    import os
    from dataclasses import asdict

    from teleview.demo.bench_demo import format_figures, run_bench

    PATHS_OF = {"page": ("page",), "server": ("server",), "both": ("server", "page")}

    within("--duration", args.duration, 5, 3600, "s")
    within("--viewers", args.viewers, 0, 8)
    check_demo_arguments(args)
    figures = run_bench(
        duration_s=args.duration,
        delay_s=args.delay,
        size=args.size,
        rate_hz=args.rate,
        browser=not args.no_browser,
        paths=() if args.no_browser else PATHS_OF[args.path][::-1],  # the ground's first
        viewers=0 if args.no_browser else args.viewers,
        progress=lambda line: print(f"bench demo: {line}", file=sys.stderr, flush=True),
    )
    print(format_figures(figures))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(asdict(figures), fh, indent=2)
        print(f"wrote {os.path.abspath(args.json)}")
    return 0


def run_bench_motion(args: argparse.Namespace) -> int:
    import json
    import os

    from teleview.demo.bench_motion import run_bench
    from teleview.demo.bench_motion_figures import format_runs

    delays = args.delay if args.delay is not None else [0.0, 1.0]
    within("--presses", args.presses, 1, 1000)
    check_demo_arguments(argparse.Namespace(delay=delays, rate=args.rate))
    within("--hold", args.hold, 0.05, 2, "s")
    load_before = os.getloadavg()
    runs = run_bench(
        delays_s=delays,
        presses=args.presses,
        hold_s=args.hold,
        size=args.size,
        rate_hz=args.rate,
        paths=PATHS_OF[args.path],
        progress=lambda line: print(f"bench motion-to-photon: {line}", file=sys.stderr, flush=True),
    )
    load_after = os.getloadavg()
    print(format_runs(runs))
    print(f"load average (1, 5, 15 min): before {load_before}, after {load_after}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(
                {
                    "runs": [r.as_json() for r in runs],
                    "load_average": {"before": load_before, "after": load_after},
                    "cpus": os.cpu_count(),
                },
                fh,
                indent=2,
            )
        print(f"wrote {os.path.abspath(args.json)}")
    return 0


def check_demo_arguments(args: argparse.Namespace) -> None:
    """What the demo passes on to its children, checked before any starts."""
    for delay in args.delay if isinstance(args.delay, list) else [args.delay]:
        within("--delay", delay, 0, 10, "s")
    within("--rate", args.rate, 1, 240, "Hz")
    for flag in ("ptz_fps", "omni_fps"):
        if hasattr(args, flag):
            within(f"--{flag.replace('_', '-')}", getattr(args, flag), 0.1, 240)
    if hasattr(args, "wander_m"):
        within("--wander-m", args.wander_m, 0, 10, "m")
        within("--plane-m", args.plane_m, 0.5, 200, "m")


def run_demo(args: argparse.Namespace) -> int:
    from teleview.demo.launch import Demo

    check_demo_arguments(args)
    host, port = host_port(args.http)
    demo = Demo(
        config=args.config,
        delay_s=args.delay,
        http=(host, port),
        zenoh_port=args.zenoh_port,
        gimbal_port=args.gimbal_port,
        size=args.size,
        rate_hz=args.rate,
        ptz_fps=args.ptz_fps,
        omni_fps=args.omni_fps,
        servo=args.servo,
        servo_dir=args.servo_dir,
        operator_listen=args.operator_listen,
        wander_m=args.wander_m,
        plane_m=args.plane_m,
    )
    stop = wait_for_signal()
    code = demo.start(stop)
    if code:
        return code
    if stop.is_set():  # stopped while starting
        return demo.stop()
    page = f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"
    print(f"teleview demo: open {page}?token={demo.tokens['pilot']}", flush=True)
    print(f"  (to watch only, without steering: {page}?token={demo.tokens['viewer']})", flush=True)
    print("  arrow keys or WASD steer, +/- zoom, P toggles prediction, Ctrl-C stops", flush=True)
    failed = 0
    try:
        while not stop.wait(0.5):  # wakes to notice a signal or a process that died
            dead = demo.dead()
            if dead:
                print(f"teleview demo: {dead} stopped unexpectedly; stopping the rest", file=sys.stderr)
                failed = 1
                break
    finally:
        failed = demo.stop() or failed
    return failed
