"""``teleview onboard`` on the simulated rig starts at once: it is up without waiting for the simulated
world, which a cold cache makes (and caches) in the background with its progress in the log, and with a
warm cache the first omni frame follows within seconds."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from teleview.common import keys, messages
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port

V = "uav1"
#: Seconds from the process's start; on our 2-core machine a warm start shows its first omni frame within
#: one or two, so a machine half as fast, or loaded by a parallel job, meets these with room to spare.
UP_WITHIN_S = 3.0
FIRST_OMNI_WARM_WITHIN_S = 10.0


@dataclass(frozen=True)
class Startup:
    up_s: float
    first_s: dict[str, float]  # camera -> first frame published, seconds after the process started
    lines: list[str]

    def describe(self) -> str:
        first = self.first_s
        return f"up {self.up_s:.2f} s, first PTZ {first['ptz']:.2f} s, first omni {first['omni']:.2f} s"


def start_onboard(cache: Path) -> Startup:
    """One start of ``teleview onboard`` with its caches in ``cache``, until both cameras have published."""
    port = free_port()
    started_ns, started = time.time_ns(), time.monotonic()
    proc = Process(["onboard", "--listen", f"tcp/{LOOPBACK}:{port}"], env={"XDG_CACHE_HOME": str(cache)})
    probe = Probe([f"tcp/{LOOPBACK}:{port}"])
    try:
        cams = {name: keys.camera(V, name, "h264") for name in ("ptz", "omni")}
        for key in cams.values():
            probe.watch(key)
        proc.wait_for(f"onboard {V}: up", 30)
        up_s = time.monotonic() - started
        first_s = {}
        for name, key in cams.items():
            probe.wait_count(key, 1, 90)
            _, _, attachment = probe.since(key, 0.0)[0]
            header = messages.decode(attachment or b"", messages.FrameHeader)
            # The publish stamp of the first frame the probe saw: that of frame 1, or later if the probe
            # connected after it (then an upper bound). Same host, same wall clock.
            first_s[name] = (header.publish_ns - started_ns) / 1e9
    finally:
        probe.close()
        code = proc.stop()
    assert code == 0, "\n".join(proc.lines[-30:])
    return Startup(up_s, first_s, proc.lines)


def test_up_at_once_and_the_first_omni_frame_soon_with_a_warm_cache(tmp_path: Path) -> None:
    cold = start_onboard(tmp_path)
    warm = start_onboard(tmp_path)
    print(f"\nonboard start, cold cache: {cold.describe()}\nonboard start, warm cache: {warm.describe()}")
    assert any("not cached yet" in line for line in cold.lines), cold.lines
    assert any("world texture: 45 % made" in line for line in cold.lines), "the cold start shows progress"
    assert list((tmp_path / "teleview").glob("bridge-8192x4096-seed7-*.npz")), "the texture was cached"
    assert any("read from the cache" in line for line in warm.lines), warm.lines
    for run in (cold, warm):
        assert run.up_s <= UP_WITHIN_S, run.describe()
        # "up" comes before the world: a cold start's first frames follow it, they do not hold it back.
        assert run.up_s < min(run.first_s.values()), run.describe()
    assert warm.first_s["omni"] <= FIRST_OMNI_WARM_WITHIN_S, warm.describe()
    assert warm.first_s["ptz"] <= FIRST_OMNI_WARM_WITHIN_S, warm.describe()
