"""The operator page's browser as the benchmarks (and the tests) drive it: Debian's Chromium through
Playwright, headless, with nothing that reaches the network, at normal priority."""

from __future__ import annotations

import os
from pathlib import Path

from teleview.harness.processes import parent_pid


def normal_priority_for_children(name: str) -> int:
    """Set every thread of this process's descendants called ``name`` that runs above normal priority
    back to niceness 0; the number of threads changed.

    Chromium run as root gives its display threads niceness -8. On an operator's own machine that is
    harmless; here, sharing two cores with the services the browser would be on another machine from,
    it takes their CPU first and the test would measure the browser's priority rather than the system.
    """
    me, changed = os.getpid(), 0
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if proc.joinpath("comm").read_text().strip() != name:
                continue
        except OSError:
            continue
        pid = ancestor = int(proc.name)
        while ancestor not in (0, 1, me):
            ancestor = parent_pid(ancestor)
        if ancestor != me:
            continue
        for task in Path(f"/proc/{pid}/task").glob("*"):
            try:
                tid = int(task.name)
                if os.getpriority(os.PRIO_PROCESS, tid) < 0:
                    os.setpriority(os.PRIO_PROCESS, tid, 0)
                    changed += 1
            except (OSError, ValueError):
                continue  # the thread ended meanwhile
    return changed


CHROMIUM = "/usr/bin/chromium"
#: Without WebGL (``--disable-3d-apis``): the page is on the server path, the ground's composites.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-3d-apis",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
#: The same Chromium with WebGL2 rasterised in software (SwiftShader): the page composes the view itself.
WEBGL_ARGS = [
    *(arg for arg in CHROMIUM_ARGS if arg not in ("--disable-gpu", "--disable-3d-apis")),
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]
