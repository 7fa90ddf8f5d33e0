"""``teleview demo``: sim-gimbal, onboard (simulated cameras), ground and operator as real processes on
loopback, each with explicit endpoints: onboard listens, ground connects to it and listens, the operator
connects to the ground."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path

from teleview.common.lifeline import Lifeline

LOOP = "127.0.0.1"
#: How long each service may take to come up: a loaded machine takes 5-20 s for some.
START_TIMEOUT_S = 120.0


class Demo:
    def __init__(
        self,
        *,
        config: str | None,
        delay_s: float,
        http: tuple[str, int],
        zenoh_port: int,
        gimbal_port: int,
        size: str,
        rate_hz: float = 30.0,
        ptz_fps: float = 25.0,
        omni_fps: float = 10.0,
        servo: bool = False,
        servo_dir: str = "out/demo-servo",
        operator_listen: Sequence[str] = (),
        wander_m: float = 0.0,
        plane_m: float | None = None,
    ) -> None:
        onboard_ep = f"tcp/{LOOP}:{zenoh_port}"
        ground_ep = f"tcp/{LOOP}:{zenoh_port + 1}"
        cfg = ["--config", config] if config else []
        #: The page's tokens (the pilot's, the viewer's), handed to the operator in files only it reads.
        self.tokens = {role: secrets.token_urlsafe(32) for role in ("pilot", "viewer")}
        self._token_dir = Path(tempfile.mkdtemp(prefix="teleview-demo-"))  # 0700
        token_files = self._token_files()
        self.specs: list[tuple[str, list[str]]] = [
            ("sim-gimbal", ["sim-gimbal", "--listen", f"udp:{LOOP}:{gimbal_port}", "--status-s", "30"]),
            # Everything shares this machine's cores: by default the omni camera runs at 10 fps, enough for
            # the fill.
            (
                "onboard",
                [
                    *onboard_args(cfg, onboard_ep, gimbal_port, ptz_fps, omni_fps),
                    *vehicle_args(wander_m, plane_m),
                ],
            ),
            (
                "ground",
                ground_args(cfg, onboard_ep, ground_ep, delay_s=delay_s, size=size, rate_hz=rate_hz),
            ),
            # Zenoh peers do not forward for each other: the operator reaches the ground for the composite
            # and the onboard service for its commands directly.
            (
                "operator",
                [
                    *operator_args(cfg, (ground_ep, onboard_ep), http, operator_listen),
                    "--tokens",
                    ",".join(token_files),
                ],
            ),
        ]
        # Commands run to the end before the services start.
        self.setup: list[list[str]] = []
        if servo:
            setup, specs = servo_cell(f"tcp/{LOOP}:{zenoh_port + 2}", servo_dir)
            self.setup += setup
            self.specs += specs
        self.servo_dir = servo_dir
        self.lifeline = Lifeline()
        self._reported: set[str] = set()

    def _token_files(self) -> list[str]:
        """Each role's token in a file of its own only this user reads: ``role=path`` for ``--tokens``."""
        files = []
        for role, token in self.tokens.items():
            path = self._token_dir / role
            path.touch(0o600)
            path.write_text(token + "\n", encoding="utf-8")
            files.append(f"{role}={path}")
        return files

    @property
    def procs(self) -> dict[str, subprocess.Popen[bytes]]:
        return {name: child.proc for name, child in self.lifeline.children.items()}

    def start(self, stop: threading.Event, timeout: float = START_TIMEOUT_S) -> int:
        """Run the setup commands, start every service and wait until each says it is up: 0, or (with
        the reason on stderr, the others stopped) 2 when one exited or was not up within ``timeout``."""
        if self.setup:
            os.makedirs(self.servo_dir, exist_ok=True)
        for args in self.setup:
            done = subprocess.run([sys.executable, "-m", "teleview.common.cli", *args], check=False)
            if done.returncode != 0:
                print(f"teleview demo: {' '.join(args[:2])} failed ({done.returncode})", file=sys.stderr)
                shutil.rmtree(self._token_dir, ignore_errors=True)
                return done.returncode
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        for name, args in self.specs:
            self.lifeline.spawn(name, [sys.executable, "-m", "teleview.common.cli", *args], env=env)
        failed = self.lifeline.wait_up(stop, timeout)
        if failed is None:
            # The operator read its tokens as it started: the files go now, so a demo killed outright
            # (SIGKILL, nothing of it left to clean up) leaves no secret behind.
            shutil.rmtree(self._token_dir, ignore_errors=True)
            return 0
        code = failed.proc.poll()
        why = f"not up after {timeout:g} s" if code is None else f"exited with status {code}"
        print(f"teleview demo: {failed.name} {why}; stopping the others", file=sys.stderr, flush=True)
        self._reported.add(failed.name)
        self.stop()
        return 2

    def dead(self) -> str | None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                return name
        return None

    def stop(self, timeout: float = 10.0) -> int:
        """Stop every process (SIGTERM, then SIGKILL after ``timeout``); 0 if all exited cleanly.

        SIGTERM rather than SIGINT: a child still importing Python ends quietly, without the traceback of
        a KeyboardInterrupt; once up, it stops the same way."""
        procs = self.procs
        for proc in reversed(list(procs.values())):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        worst = 0
        for name, proc in procs.items():
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
            if proc.returncode not in (0, -signal.SIGTERM) and name not in self._reported:
                print(f"teleview demo: {name} exited with {proc.returncode}", file=sys.stderr, flush=True)
                self._reported.add(name)
                worst = worst or 1
        self.lifeline.close()
        shutil.rmtree(self._token_dir, ignore_errors=True)
        return worst


def servo_cell(servo_ep: str, servo_dir: str) -> tuple[list[list[str]], list[tuple[str, list[str]]]]:
    """The robot cell's setup commands and services, on a Zenoh endpoint of its own."""
    # The robot cell, on a Zenoh port of its own: first the teaching stage on a pair of the
    # simulated cell at the goal, then the servo loop with the simulated arm measuring its pose from
    # the simulated stereo camera's pairs, which reach it 2.5 s late.
    pair, teach = os.path.join(servo_dir, "goal-pair.png"), os.path.join(servo_dir, "teach.yaml")
    # The camera 2x2 binned (640x480, 800 px focal length): the display's processes share the cores.
    goal, camera = "0.3,0.1,0.4,0,0,0", ["--size", "640x480", "--focal-px", "800"]
    setup = [
        ["stereo", "snapshot", "--pose", goal, *camera, "--out", pair],
        [
            "servo",
            "teach",
            pair,
            "--side-by-side",
            "--at",
            "320,240",
            "--focal-px",
            "800",
            "--tcp",
            goal,
            "--out",
            teach,
        ],
    ]
    specs: list[tuple[str, list[str]]] = [
        (
            "servo",
            [
                "servo",
                "--listen",
                servo_ep,
                "--start-running",  # the simulated cell starts on vision's first pose
                "--teach",
                teach,
                "--focal-px",
                "800",
                "--vision-timeout",
                "1",
            ],
        ),
        ("stereo-source", ["stereo", "source", "--connect", servo_ep, "--vision-delay", "2.5", *camera]),
    ]
    return setup, specs


def onboard_args(
    cfg: list[str], onboard_ep: str, gimbal_port: int, ptz_fps: float, omni_fps: float
) -> list[str]:
    return [
        "onboard",
        *cfg,
        "--listen",
        onboard_ep,
        "--gimbal",
        f"udp:{LOOP}:{gimbal_port}",
        "--ptz-fps",
        str(ptz_fps),
        "--omni-fps",
        str(omni_fps),
        # One machine, loopback: no radio to fit the video to, and a busy CPU's delays
        # would read as a congested link.
        "--no-adapt-to-link",
        # ... and the video is what this machine is for: the cameras' threads are not made to
        # yield to the display's processes, which need their frames.
        "--video-nice",
        "0",
    ]


def vehicle_args(wander_m: float, plane_m: float | None) -> list[str]:
    """The simulated vehicle: a plane in the scene ``plane_m`` ahead, and a hover wander of ``wander_m``
    (with a rangefinder to the plane), which the ground predicts through."""
    plane = [] if plane_m is None else ["--sim-plane-m", str(plane_m)]
    return [*plane, *(["--wander-m", str(wander_m)] if wander_m > 0 else [])]


def ground_args(
    cfg: list[str], onboard_ep: str, ground_ep: str, *, delay_s: float, size: str, rate_hz: float
) -> list[str]:
    return [
        "ground",
        *cfg,
        "--connect",
        onboard_ep,
        "--listen",
        ground_ep,
        "--delay",
        str(delay_s),
        "--size",
        size,
        # Two cores render the cameras, compose and paint the page here: a 30 Hz display
        # leaves the cameras the CPU that keeps the content fresh (a ground station of its own
        # composes at 60 Hz).
        "--rate",
        str(rate_hz),
    ]


def operator_args(
    cfg: list[str], endpoints: tuple[str, str], http: tuple[str, int], operator_listen: Sequence[str]
) -> list[str]:
    return [
        "operator",
        *cfg,
        "--connect",
        endpoints[0],
        "--connect",
        endpoints[1],
        "--http",
        f"{http[0]}:{http[1]}",
        *(arg for endpoint in operator_listen for arg in ("--listen", endpoint)),
    ]
