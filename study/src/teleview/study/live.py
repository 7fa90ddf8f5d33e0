"""``teleview study simulate --live``: a simulated operator through the real services in real time.

For each task the simulated rig's onboard service (the task on a plane in its scene, the gimbal
in-process) and the ground service run on loopback as ``teleview demo`` runs them; the operator is a Zenoh
peer of both, as the operator page's server is. Before each run it sets the ground's display delay (as
``teleview study run`` does) and sends the gimbal to the start; then it sees each composite (with
prediction) or the delayed view (without) as it arrives, and its stick goes to the gimbal as gimbal
commands. The dot's path is the gimbal's attitude as the onboard service reports it, at each picture.

The services are set up as the in-process simulation's rig (:class:`~teleview.study.simulate.
SimSettings`): the PTZ at the simulated camera's size and rate (the same field of view: larger pixels),
the composite at the display's size and rate, so the two ways of running can be compared.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import zenoh

from teleview.common import keys, messages
from teleview.common.handoff import Latest
from teleview.common.lifeline import Lifeline
from teleview.common.rig import RigConfig
from teleview.common.session import COMMANDS, open_session, publisher
from teleview.common.study_tasks import AcquisitionTask, TrackingTask, cursor_on_plane
from teleview.harness.processes import LOOPBACK, free_ports
from teleview.study.operators import Operator, OperatorModel
from teleview.study.scoring import RunResult
from teleview.study.simulate import (
    PREROLL_S,
    Condition,
    SimSettings,
    finished,
    score,
    start_attitude,
    time_limit_s,
)

NS = 1_000_000_000
#: How long the services may take to come up (a loaded two-core machine takes 5-20 s).
START_TIMEOUT_S = 120.0
#: How long the gimbal may take to reach a run's start, and how close counts as there (degrees).
AT_START_TIMEOUT_S = 20.0
AT_START_DEG = 0.2
#: How close to the run's delay the pictures' age must be before it starts (the ground was told it).
AT_DELAY_S = 0.25
#: No picture for this long: the services have failed.
PICTURE_TIMEOUT_S = 10.0
#: How often a wait for a picture looks whether a service died (a process's end cannot wake the wait).
DEATH_CHECK_S = 0.5


class LiveError(RuntimeError):
    """The live services failed: one did not come up, exited, or stopped sending pictures."""


def rig_file(settings: SimSettings, task: str) -> str:
    """The services' config: the in-process simulation's camera and display, the task in the scene."""
    full = RigConfig().ptz
    scale = full.width / settings.camera_size[0]
    w, h = settings.camera_size
    dw, dh = settings.display_size
    return (
        f"ptz: {{width: {w}, height: {h}, pixel_size_um: {full.pixel_size_um * scale:g}}}\n"
        "onboard:\n"
        f"  ptz: {{type: sim, fps: {settings.camera_hz:g}, encoding: jpeg}}\n"
        "  omni: {type: sim, fps: 5, encoding: jpeg, scale: 0.5}\n"
        "  gimbal: {type: sim}\n"
        f"  zoom_mm: {settings.zoom_mm:g}\n"
        f"  sim_task: {{task: {task}, distance_m: {settings.distance_m:g}}}\n"
        "  adapt_to_link: false\n"
        "  video_nice: 0\n"
        f"ground: {{rate: {settings.display_hz:g}, size: [{dw}, {dh}]}}\n"
    )


class Services:
    """The onboard and ground services for one task, on loopback, until :meth:`close`."""

    def __init__(self, workdir: Path, settings: SimSettings, task: str) -> None:
        self.task = task
        port = free_ports(2)
        self.onboard_ep, self.ground_ep = f"tcp/{LOOPBACK}:{port}", f"tcp/{LOOPBACK}:{port + 1}"
        config = workdir / f"live-{task}.yaml"
        config.write_text(rig_file(settings, task))
        self.specs = {
            "onboard": ["onboard", "--config", str(config), "--listen", self.onboard_ep],
            "ground": [
                "ground",
                "--config",
                str(config),
                "--connect",
                self.onboard_ep,
                "--listen",
                self.ground_ep,
            ],
        }
        self.logs = {name: workdir / f"{name}.log" for name in self.specs}
        self.lifeline = Lifeline()

    def start(self, stop: threading.Event) -> None:
        """Both services up (their logs in the work folder), or :class:`LiveError` with the failed one's
        last words."""
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        for name, args in self.specs.items():
            with self.logs[name].open("ab") as log:
                argv = [sys.executable, "-m", "teleview.common.cli", *args]
                self.lifeline.spawn(name, argv, env=env, output=log)
        failed = self.lifeline.wait_up(stop, START_TIMEOUT_S)
        if failed is not None:
            code = failed.proc.poll()
            self.close()
            why = f"was not up after {START_TIMEOUT_S:g} s" if code is None else f"exited with {code}"
            raise LiveError(f"the live {failed.name} service {why}{self.last_words(failed.name)}")

    def last_words(self, name: str) -> str:
        lines = self.logs[name].read_text(errors="replace").splitlines()[-5:]
        return "".join(f"\n  {name}: {line}" for line in lines)

    def dead(self) -> str | None:
        """The first service that has exited, with its last words (None while both run)."""
        for name, child in self.lifeline.children.items():
            if child.proc.poll() is not None:
                return f"{name} service exited ({child.proc.returncode}){self.last_words(name)}"
        return None

    def close(self) -> None:
        for child in self.lifeline.children.values():
            if child.proc.poll() is None:
                child.proc.terminate()
        for child in self.lifeline.children.values():
            try:
                child.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait(5.0)
        self.lifeline.close()


class StudyLink:
    """The operator's side of the services: the newest picture of a view, the newest gimbal attitude, and
    the stick as gimbal commands."""

    def __init__(self, services: Services, vehicle: str) -> None:
        self.services, self.vehicle = services, vehicle
        self.session = open_session(connect=[services.onboard_ep, services.ground_ep])
        self._picture: Latest[tuple[messages.CompositeHeader, bytes]] = Latest()  # of the watched view
        self._attitude: Latest[messages.AttitudeSample] = Latest()
        self._view = "composite"
        self._subs = [
            self.session.declare_subscriber(keys.gimbal_attitude(vehicle), self._on_attitude),
            self.session.declare_subscriber(keys.view(vehicle, "composite"), self._on_picture),
            self.session.declare_subscriber(keys.view(vehicle, "delayed"), self._on_picture),
        ]
        self._cmd = publisher(self.session, keys.gimbal_cmd(vehicle), COMMANDS)
        self._delay = publisher(self.session, keys.display_delay(vehicle), COMMANDS)

    def set_delay(self, delay_s: float) -> None:
        """The ground's display delay from now on."""
        self._delay.put(messages.encode(messages.DisplayDelay(sent_ns=time.time_ns(), delay_s=delay_s)))

    def watch(self, view: str) -> None:
        """Take pictures of ``view`` (``composite`` or ``delayed``) from now on."""
        self._view = view
        self._picture.clear()

    def _on_attitude(self, sample: zenoh.Sample) -> None:
        try:
            attitude = messages.decode(sample.payload.to_bytes(), messages.AttitudeSample)
        except messages.MessageError:
            return
        self._attitude.put(attitude)

    def _on_picture(self, sample: zenoh.Sample) -> None:
        if sample.attachment is None:
            return
        try:
            header = messages.decode(sample.attachment.to_bytes(), messages.CompositeHeader)
        except messages.MessageError:
            return
        if header.view == self._view:
            self._picture.put((header, sample.payload.to_bytes()))

    def next_picture(self) -> tuple[messages.CompositeHeader, np.ndarray, messages.AttitudeSample]:
        """The next picture of the watched view (the newest: one that came while the operator looked at
        the last is skipped), decoded, with the gimbal's attitude when it came."""
        deadline = time.monotonic() + PICTURE_TIMEOUT_S
        while (picture := self._picture.take(DEATH_CHECK_S)) is None or self._attitude.peek() is None:
            dead = self.services.dead()  # a service that died is named within DEATH_CHECK_S
            if dead is not None:
                raise LiveError(f"the live {dead}")
            if time.monotonic() > deadline:
                raise LiveError(f"no picture of view/{self._view} for {PICTURE_TIMEOUT_S:g} s")
        (header, jpeg), attitude = picture, self._attitude.peek()
        assert attitude is not None
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise LiveError(f"picture {header.seq} of view/{header.view} does not decode")
        return header, image, attitude

    def command(self, yaw: float, pitch: float, *, mode: Literal["rate", "angle"] = "rate") -> None:
        cmd = messages.GimbalCommand(
            sent_ns=time.time_ns(), mode=mode, yaw=yaw, pitch=pitch, source="study-live"
        )
        self._cmd.put(messages.encode(cmd))

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._cmd.undeclare()
        self._delay.undeclare()
        self.session.close()


def _attitude_deg(attitude: messages.AttitudeSample) -> tuple[float, float]:
    from teleview.common.geometry import euler_from_quat  # noqa: PLC0415

    yaw, pitch, _ = euler_from_quat(np.asarray(attitude.q))
    return math.degrees(yaw), math.degrees(pitch)


def _to_start(link: StudyLink, start: tuple[float, float], delay_s: float, stop: threading.Event) -> None:
    """The gimbal to the run's start, held there until the display, at the run's delay, has shown it
    still for the preroll."""
    deadline = time.monotonic() + AT_START_TIMEOUT_S
    while not stop.is_set():
        link.command(*start, mode="angle")
        _, _, attitude = link.next_picture()
        yaw, pitch = _attitude_deg(attitude)
        if math.hypot(yaw - start[0], pitch - start[1]) < AT_START_DEG:
            break
        if time.monotonic() > deadline:
            raise LiveError(
                f"the gimbal did not reach the start ({start[0]:.1f}, {start[1]:.1f})° "
                f"in {AT_START_TIMEOUT_S:g} s (at {yaw:.1f}, {pitch:.1f})"
            )
    there, deadline = time.time_ns(), time.monotonic() + AT_START_TIMEOUT_S + delay_s
    while not stop.is_set():  # the delayed picture catches up with the start, then stands still
        link.command(*start, mode="angle")
        header, _, _ = link.next_picture()
        at_delay = abs(header.content_age_s - delay_s) < AT_DELAY_S
        if at_delay and header.display_ns >= there + round((delay_s + PREROLL_S) * NS):
            return
        if time.monotonic() > deadline:
            raise LiveError(f"the ground shows {header.content_age_s:.2f} s old pictures, not {delay_s:g} s")


def live_run(
    link: StudyLink,
    condition: Condition,
    model: OperatorModel,
    *,
    settings: SimSettings,
    tracking: TrackingTask,
    acquisition: AcquisitionTask,
    seed: int,
    stop: threading.Event,
) -> RunResult | None:
    """One run through the services (None when ``stop`` was set during it)."""
    rng = np.random.default_rng(seed)
    full = RigConfig().ptz.model()
    focal = full.focal_px(settings.zoom_mm) * settings.display_size[0] / full.width
    operator = Operator(model, focal, rng, task=condition.task)
    link.watch("composite" if condition.prediction else "delayed")
    link.set_delay(condition.delay_s)
    start = start_attitude(condition, tracking, acquisition, settings.distance_m)
    _to_start(link, start, condition.delay_s, stop)
    path: list[tuple[float, float, float]] = []
    limit, most = time_limit_s(condition, tracking, acquisition), settings.full_stick_deg_s
    t0 = time.monotonic()
    while not stop.is_set():
        _, image, attitude = link.next_picture()
        t = time.monotonic() - t0
        u, v = cursor_on_plane(np.asarray(attitude.q), settings.distance_m)
        path.append((t, float(u), float(v)))
        if finished(condition, tracking, acquisition, path) or t > limit:
            link.command(0.0, 0.0)
            focal_px = full.focal_px(settings.zoom_mm)
            return score(
                condition,
                path,
                operator,
                tracking=tracking,
                acquisition=acquisition,
                settings=settings,
                focal_px=focal_px,
            )
        yaw, pitch = operator.look(image, t)
        link.command(max(-most, min(most, yaw)), max(-most, min(most, pitch)))
    link.command(0.0, 0.0)
    return None


@contextmanager
def live_services(
    workdir: Path, settings: SimSettings, task: str, *, stop: threading.Event, vehicle: str
) -> Iterator[StudyLink]:
    """The services for ``task`` up, and the operator's link to them, until the block ends."""
    services = Services(workdir, settings, task)
    services.start(stop)
    try:
        link = StudyLink(services, vehicle)
        try:
            yield link
        finally:
            link.close()
    finally:
        services.close()
