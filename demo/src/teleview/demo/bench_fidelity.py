"""``teleview bench fidelity``: the composite the operator sees, scored against the truth, live.

``teleview onboard`` and ``teleview ground`` run as processes on loopback, the ground reaching the drone
through a Toxiproxy link with a network profile. The gimbal follows a script at each display delay: still,
a 30 °/s pan back and forth, a step. Every ``predictive`` and ``delayed`` view the ground publishes is
kept, with the simulated cameras' true pointing (each frame's header says it) and the omni stream as
sent. Only once the services have stopped is anything scored (:mod:`teleview.demo.fidelity_score`), so
the scoring never takes the CPU from the system it measures.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

from teleview.common import chunks, keys, messages
from teleview.common.netem import PROFILES, ToxiproxyServer
from teleview.harness.processes import LinkedServices, Probe, onboard_and_ground

V = "uav1"
Mode = Literal["rate", "angle"]
MOTIONS = ("still", "pan", "step")
PAN_DEG_S = 30.0
PAN_LEG_S = 2.0  # back and forth: ±30° about where it started
STEP_DEG = 20.0
COMMAND_PERIOD_S = 0.1  # within the onboard watchdog's 0.5 s
#: Composites this soon after a motion starts are not its own (the gimbal is still leaving the last one).
SETTLE_S = 0.5
#: When, within the first still period, the omni's keyframe is asked for.
KEYFRAME_AT = 0.4


@dataclass(frozen=True)
class Segment:
    """One motion at one display delay: the composites whose display time (wall clock, ns) falls in it."""

    delay_s: float
    motion: str
    start_ns: int
    end_ns: int


@dataclass
class Recording:
    """What a run kept: each view's (JPEG, header) as published, the PTZ headers (their true pointing)
    and the omni's access units as sent, the script's segments and when a keyframe was asked for."""

    profile: str
    views: list[tuple[bytes, messages.CompositeHeader]] = field(default_factory=list)
    ptz: list[messages.FrameHeader] = field(default_factory=list)
    omni: list[tuple[messages.FrameHeader, bytes]] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)
    keyframe_ns: list[int] = field(default_factory=list)
    ground_health: list[messages.Health] = field(default_factory=list)


@dataclass(frozen=True)
class Script:
    """How long each motion lasts (s) and the display delays it is run at."""

    motion_s: float = 6.0
    delays_s: tuple[float, ...] = (0.0, 1.0)


class Driver:
    """Moves the gimbal as the script says, from beside the drone."""

    def __init__(self, drone: Probe, stop: threading.Event) -> None:
        self.drone, self.stop = drone, stop
        self.yaw_deg = 0.0  # where the last step went

    def _send(self, mode: Mode, yaw: float, pitch: float) -> None:
        cmd = messages.GimbalCommand(sent_ns=time.time_ns(), mode=mode, yaw=yaw, pitch=pitch, source="bench")
        self.drone.put(keys.gimbal_cmd(V), messages.encode(cmd))

    def hold(self, seconds: float, command: Callable[[float], tuple[Mode, float, float] | None]) -> None:
        """``command(t)`` every period for ``seconds`` (None: send nothing, the gimbal stays)."""
        started = time.monotonic()
        while (t := time.monotonic() - started) < seconds:
            wanted = command(t)
            if wanted is not None:
                self._send(*wanted)
            if self.stop.wait(COMMAND_PERIOD_S):
                raise InterruptedError("the bench was stopped")

    def motion(self, motion: str, seconds: float) -> None:
        if motion == "still":
            self.hold(seconds, lambda _t: None)
        elif motion == "pan":
            self.hold(seconds, pan_rate)
        else:
            self.yaw_deg = STEP_DEG if self.yaw_deg <= 0 else 0.0
            target = self.yaw_deg
            self.hold(seconds, lambda _t: ("angle", target, 0.0))


def pan_rate(t: float) -> tuple[Mode, float, float]:
    """30 °/s, the first leg half as long, so the pan swings about where it started."""
    leg = int((t + PAN_LEG_S / 2) // PAN_LEG_S)
    return ("rate", PAN_DEG_S if leg % 2 == 0 else -PAN_DEG_S, 0.0)


@contextmanager
def services(
    profile: str, size: str, rate_hz: float, onboard_config: str | None
) -> Iterator[tuple[LinkedServices, Probe, Probe]]:
    """Onboard and ground through ``profile``; a probe at the ground's side and one beside the drone."""
    config = ["--config", onboard_config] if onboard_config else []
    with (
        ToxiproxyServer("127.0.0.1") as server,
        onboard_and_ground(
            server,
            f"fidelity-{profile}",
            PROFILES[profile],
            onboard_args=["--video-nice", "0", *config],
            ground_size=size,
            ground_args=["--rate", f"{rate_hz:g}"],
        ) as cell,
    ):
        station, drone = Probe([cell.ground_endpoint]), Probe([cell.onboard_endpoint])
        try:
            yield cell, station, drone
        finally:
            station.close()
            drone.close()


def set_delay(station: Probe, delay_s: float) -> None:
    msg = messages.DisplayDelay(sent_ns=time.time_ns(), delay_s=delay_s)
    station.put(keys.display_delay(V), messages.encode(msg))


def newest_age(station: Probe) -> float:
    """The newest composite's content age (s); called with the probe's lock held."""
    samples = station.samples[keys.view(V)]
    if not samples:
        return -1.0
    return messages.decode(samples[-1][2] or b"", messages.CompositeHeader).content_age_s


def run(
    *,
    profile: str,
    script: Script,
    size: str = "960x540",
    rate_hz: float = 30.0,
    onboard_config: str | None = None,
    progress: Callable[[str], None] = lambda _line: None,
) -> Recording:
    """The script through live services; what they published, to be scored."""
    recording = Recording(profile)
    stop = threading.Event()
    with services(profile, size, rate_hz, onboard_config) as (cell, station, drone):
        for key in (keys.view(V), keys.view(V, "delayed"), keys.health(V, "ground")):
            station.watch(key)
        for camera in ("ptz", "omni"):
            drone.watch(keys.camera(V, camera, "h264"))
        driver = Driver(drone, stop)
        try:
            station.wait_until(lambda: newest_age(station) >= 0, 120, "the first composite")
            for delay in script.delays_s:
                _at_delay(
                    recording,
                    station,
                    drone,
                    driver,
                    delay_s=delay,
                    motion_s=script.motion_s,
                    progress=progress,
                )
        except AssertionError as failure:
            raise cell.explain(failure) from None
        _collect(recording, station, drone)
    return recording


def _at_delay(
    recording: Recording,
    station: Probe,
    drone: Probe,
    driver: Driver,
    *,
    delay_s: float,
    motion_s: float,
    progress: Callable[[str], None],
) -> None:
    set_delay(station, delay_s)
    station.wait_until(lambda: newest_age(station) >= delay_s - 0.05, 30, f"composites {delay_s:g} s old")
    for motion in MOTIONS:
        progress(f"{recording.profile}, display delay {delay_s:g} s: {motion} for {motion_s:g} s")
        start = time.time_ns()
        if motion == "still" and not recording.keyframe_ns:
            driver.hold(motion_s * KEYFRAME_AT, lambda _t: None)
            request = messages.KeyframeRequest(sent_ns=time.time_ns(), reason="bench fidelity")
            drone.put(keys.keyframe_request(V, "omni"), messages.encode(request))
            recording.keyframe_ns.append(time.time_ns())
            driver.hold(motion_s * (1 - KEYFRAME_AT), lambda _t: None)
        else:
            driver.motion(motion, motion_s)
        settle = 0 if motion == "step" else int(SETTLE_S * 1e9)
        recording.segments.append(Segment(delay_s, motion, start + settle, time.time_ns()))


def _collect(recording: Recording, station: Probe, drone: Probe) -> None:
    for view in ("composite", "delayed"):
        for _, jpeg, attachment in station.since(keys.view(V, view), 0.0):
            recording.views.append((jpeg, messages.decode(attachment or b"", messages.CompositeHeader)))
    for _, payload, _ in station.since(keys.health(V, "ground"), 0.0):
        recording.ground_health.append(messages.decode(payload, messages.Health))
    for _, _, attachment in drone.since(keys.camera(V, "ptz", "h264"), 0.0):
        header = messages.decode(attachment or b"", messages.FrameHeader)
        if header.chunk == 0:
            recording.ptz.append(header)
    assembler = chunks.Assembler()
    for _, piece, attachment in drone.since(keys.camera(V, "omni", "h264"), 0.0):
        whole = assembler.add(messages.decode(attachment or b"", messages.FrameHeader), piece)
        if whole is not None:
            recording.omni.append(whole)
