"""``teleview bench fidelity``'s run from the command line: the live run, the scoring, the table and the
JSON (:mod:`teleview.demo.bench_fidelity`, :mod:`teleview.demo.fidelity_score`)."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from teleview.common.rig import load_rig
from teleview.demo.bench_fidelity import Recording, Script, run
from teleview.demo.fidelity_score import (
    FidelityRow,
    OmniStill,
    Truth,
    as_json,
    omni_still,
    score_views,
    summarize,
)
from teleview.sim.world import default_world


def format_rows(rows: Sequence[FidelityRow]) -> str:
    head = ("profile", "delay", "motion", "view", "region", "p50 dB", "p5 dB", "offline", "gap", "cover", "n")
    lines = ["{:<10} {:>5} {:<6} {:<10} {:<6} {:>7} {:>7} {:>7} {:>6} {:>6} {:>5}".format(*head)]
    for r in rows:
        lines.append(
            f"{r.profile:<10} {r.delay_s:>5g} {r.motion:<6} {r.view:<10} {r.region:<6} {r.psnr_p50:>7.2f} "
            f"{r.psnr_p5:>7.2f} {r.offline_p50:>7.2f} {r.offline_p50 - r.psnr_p50:>6.2f} "
            f"{r.coverage * 100:>5.1f}% {r.views:>5}"
        )
    return "\n".join(lines)


def format_still(profile: str, still: OmniStill) -> str:
    def s(v: float | None, unit: str) -> str:
        return "never" if v is None else f"{v:.2f}{unit}"

    return (
        f"{profile}: the omni picture the ground holds (body still) reached 30 dB "
        f"{s(still.first_keyframe_s, ' s')} after the first keyframe and "
        f"{s(still.requested_keyframe_s, ' s')} after the asked-for one; "
        f"least once there {s(still.least_after_db, ' dB')}, last {s(still.final_db, ' dB')}"
    )


def stream_quality(recording: Recording) -> dict[str, dict[str, float | int | str]]:
    """Each stream's coded quality in the ground's last health report that has both cameras."""
    for health in reversed(recording.ground_health):
        cameras = {c: health.cameras.get(c, {}) for c in ("ptz", "omni")}
        if all("coded_bpp" in figures for figures in cameras.values()):
            return {c: {k: v for k, v in f.items() if k.startswith("coded_")} for c, f in cameras.items()}
    return {}


def main(
    *,
    profiles: Sequence[str],
    script: Script,
    size: str,
    rate_hz: float,
    onboard_config: str | None,
    json_path: str | None,
) -> int:
    def progress(line: str) -> None:
        print(f"bench fidelity: {line}", file=sys.stderr, flush=True)

    rig = load_rig(onboard_config)
    world = default_world()
    rows: list[FidelityRow] = []
    stills: dict[str, OmniStill] = {}
    coded: dict[str, dict[str, dict[str, float | int | str]]] = {}
    load_before = os.getloadavg()
    for profile in profiles:
        recording = run(
            profile=profile,
            script=script,
            size=size,
            rate_hz=rate_hz,
            onboard_config=onboard_config,
            progress=progress,
        )
        progress(f"{profile}: {len(recording.views)} views kept; scoring them against the truth")
        truth = Truth(world, rig, recording.ptz)
        rows += summarize(profile, score_views(recording, truth, rig))
        stills[profile] = omni_still(recording, truth)
        coded[profile] = stream_quality(recording)
    print(format_rows(rows))
    for profile, still in stills.items():
        print(format_still(profile, still))
    if json_path:
        doc = as_json(rows, stills) | {
            "ground_quality": coded,
            "settings": {
                "motion_s": script.motion_s,
                "delays_s": list(script.delays_s),
                "size": size,
                "rate_hz": rate_hz,
                "onboard_config": onboard_config,
            },
            "load_average": {"before": load_before, "after": os.getloadavg()},
            "cpus": os.cpu_count(),
        }
        Path(json_path).write_text(json.dumps(doc, indent=2))
        print(f"wrote {os.path.abspath(json_path)}")
    return 0
