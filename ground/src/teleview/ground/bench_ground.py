"""``teleview bench ground``: the live display's latency and load, with a real onboard service feeding it.

``teleview onboard`` runs as its own process (simulated PTZ at 30 fps, omni at 15 fps, gimbal at 100 Hz);
the ground service runs here, so its CPU time is this process's. Latency is the time from the arrival of
an attitude sample to the publication of the composite that used it.
"""

from __future__ import annotations

import resource
import sys
import threading
import time
from dataclasses import dataclass, field

import msgspec
import numpy as np
from tqdm import tqdm

from teleview.common import keys, messages
from teleview.common.config import replaced
from teleview.common.rig import RigConfig
from teleview.common.session import COMMANDS, publisher
from teleview.ground.service import GroundService
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port


@dataclass(frozen=True)
class GroundFigures:
    duration_s: float
    composites_per_s: float
    latency_p50_ms: float
    latency_p95_ms: float
    first_half_p50_ms: float
    second_half_p50_ms: float
    cpu_percent: float
    received_ptz_fps: float
    received_omni_fps: float
    dropped_frames: int
    viewer_composites_per_s: float
    #: CPU of each stage of the service (its threads' own), and the rest of the process (OpenCV's worker
    #: threads, Zenoh, the interpreter), in % of one core.
    cpu_percent_by_stage: dict[str, float] = field(default_factory=dict)
    #: What paced the display loop, averaged over the window: a composite's wall-time cost (compose,
    #: encode, publish), the share of the time the loop may be busy (less under CPU pressure) and the
    #: machine's CPU pressure. The loop's rate is at most ``share / cost`` (and the display rate).
    render_cost_ms: float = 0.0
    #: The compositor's own wall time per composite, p50, over the same window: the latency's floor.
    compose_p50_ms: float = 0.0
    render_share: float = 0.0
    cpu_pressure: float = 0.0


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run_bench(
    *,
    duration_s: float = 60.0,
    size: tuple[int, int] = (1280, 720),
    pan_deg_s: float = 0.0,
    progress: bool = True,
) -> GroundFigures:
    port = free_port()
    onboard = Process(
        ["onboard", "--listen", f"tcp/{LOOPBACK}:{port}", "--ptz-fps", "30", "--omni-fps", "15"]
    )
    ground_port = free_port()
    rig = RigConfig()
    ground = GroundService(
        msgspec.structs.replace(rig, ground=replaced(rig.ground, name="ground", size=size, rate=60.0)),
        connect=[f"tcp/{LOOPBACK}:{port}"],
        listen=[f"tcp/{LOOPBACK}:{ground_port}"],
    )
    viewer: Probe | None = None
    try:
        onboard.wait_for("onboard uav1: up", 120)
        ground.start()
        viewer = Probe(
            [f"tcp/{LOOPBACK}:{ground_port}"]
        )  # a display receiving the composites, as the operator
        viewer.watch(keys.view("uav1"))
        _wait_for_composites(ground)
        return _measure(ground, viewer, duration_s=duration_s, pan_deg_s=pan_deg_s, progress=progress)
    finally:
        if viewer is not None:
            viewer.close()
        ground.close()
        onboard.stop()


def _wait_for_composites(ground: GroundService) -> None:
    """Until composites flow (the onboard world takes seconds to build)."""
    warm = threading.Event()
    deadline = time.monotonic() + 120
    while ground.published < 60 and time.monotonic() < deadline:
        warm.wait(0.2)  # until composites flow (the onboard world takes seconds to build)
    if ground.published < 60:
        raise RuntimeError("no composites within 120 s; is teleview onboard running?")


def _measure(
    ground: GroundService, viewer: Probe, *, duration_s: float, pan_deg_s: float, progress: bool
) -> GroundFigures:
    warm = threading.Event()
    ground.latencies_ms.clear()
    ground.compose_ms.clear()
    start_pub, start_rx = ground.published, dict(ground.received)
    start_view = viewer.count(keys.view("uav1"))
    t0, cpu0, stages0 = time.monotonic(), _cpu_s(), ground.cpu.totals_ns()
    halves: list[list[float]] = [[], []]
    pacing: list[tuple[float, float, float]] = []
    ticks = int(duration_s * 10)
    assert ground.session is not None
    pan = publisher(ground.session, keys.gimbal_cmd("uav1"), COMMANDS)
    for i in tqdm(range(ticks), desc="bench ground", disable=not progress, file=sys.stderr):
        if pan_deg_s:  # a rate command every tick keeps the onboard's command watchdog content
            pan.put(messages.encode(messages.GimbalCommand(sent_ns=time.time_ns(), yaw=pan_deg_s)))
        warm.wait(0.1)  # the measurement window itself
        pacer = ground.pacer
        pressure = 0.0 if pacer.pressure is None else pacer.pressure.value
        pacing.append((pacer.cost_ms, pacer.effective_share, pressure))
        while ground.latencies_ms:
            halves[0 if i < ticks // 2 else 1].append(ground.latencies_ms.popleft())
    elapsed = time.monotonic() - t0
    cpu = _cpu_s() - cpu0
    stages = {k: (v - stages0.get(k, 0)) / 1e9 for k, v in ground.cpu.totals_ns().items()}
    by_stage = {k: round(100 * v / elapsed, 1) for k, v in sorted(stages.items())}
    by_stage["other"] = round(100 * (cpu - sum(stages.values())) / elapsed, 1)
    all_lat = np.array(halves[0] + halves[1])
    return GroundFigures(
        duration_s=round(elapsed, 2),
        composites_per_s=round((ground.published - start_pub) / elapsed, 2),
        latency_p50_ms=round(float(np.percentile(all_lat, 50)), 2),
        latency_p95_ms=round(float(np.percentile(all_lat, 95)), 2),
        first_half_p50_ms=round(float(np.percentile(halves[0], 50)), 2),
        second_half_p50_ms=round(float(np.percentile(halves[1], 50)), 2),
        cpu_percent=round(100 * cpu / elapsed, 1),
        received_ptz_fps=round((ground.received["ptz"] - start_rx.get("ptz", 0)) / elapsed, 2),
        received_omni_fps=round((ground.received["omni"] - start_rx.get("omni", 0)) / elapsed, 2),
        dropped_frames=sum(q.dropped for q in ground.queues.values()),
        viewer_composites_per_s=round((viewer.count(keys.view("uav1")) - start_view) / elapsed, 2),
        cpu_percent_by_stage=by_stage,
        render_cost_ms=round(float(np.mean([p[0] for p in pacing])), 2),
        compose_p50_ms=round(float(np.percentile(list(ground.compose_ms), 50)), 2),
        render_share=round(float(np.mean([p[1] for p in pacing])), 3),
        cpu_pressure=round(float(np.mean([p[2] for p in pacing])), 3),
    )
