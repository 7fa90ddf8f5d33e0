"""Fitting the video to the link: JPEG quality, size and rate, or a bitrate, follow the ground's reports.

Twice a second the ground reports how each stream reached it over the last second: frames per second and
their age on arrival (median, p95, least). The attitude stream is the probe: its samples are tiny and
steady, so the amount by which their median and p95 age exceed the lowest of the last half minute is the
time they now spend queued behind video somewhere on the way (a slow radio, a proxy, socket buffers);
each is compared with its own best, so that a link's steady jitter does not read as queueing. Queueing
above :data:`QUEUE_HIGH_S`, or frames lost (gaps in a camera's frame numbers), steps every camera down a
:data:`LADDER` of settings together (two reports in a row, so one late burst of a busy host does not);
a few reports in a row below :data:`QUEUE_LOW_S` step them back up, though not to a level that congested
the link in the last :data:`RETRY_AFTER_S`.
After a step down the controller waits for the queue it built to drain before judging again, so one burst
does not send it to the bottom. It starts at :data:`START_LEVEL` when the first report comes, a rate any
useful link carries, and climbs from there.

Inter-coded cameras (H.264/H.265) do not use the ladder: the same reports drive their bitrate target
(:mod:`teleview.onboard.rate_control`), at their configured size and rate.

Without feedback (no ground, or an older one) a camera keeps its configured settings.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

from teleview.common.messages import CameraFeedback, LinkFeedback
from teleview.onboard.rate_control import BitrateController


@dataclass(frozen=True)
class Setting:
    """JPEG quality (capped by the camera's own), scale of the camera's size, and the highest rate."""

    quality: int
    scale: float
    max_fps: float


#: From the camera's configured settings (level 0) down to a trickle that still shows the scene.
LADDER = (
    Setting(100, 1.0, 1000.0),
    Setting(70, 1.0, 1000.0),
    Setting(60, 0.75, 1000.0),
    Setting(50, 0.5, 1000.0),
    Setting(50, 0.5, 10.0),
    Setting(45, 0.5, 6.0),
    Setting(40, 0.35, 5.0),
    Setting(35, 0.25, 4.0),
    Setting(30, 0.25, 2.0),
    Setting(30, 0.2, 1.0),
)
GOOD_REPORTS_TO_CLIMB = 2
BAD_REPORTS_TO_DROP = 2
START_LEVEL = 4
QUEUE_HIGH_S = 0.020
QUEUE_LOW_S = 0.008
RETRY_AFTER_S = 20.0  # a level that congested the link is not tried again sooner
OMNI_RATE_SHARE = 0.5  # on a constrained link the omni camera, which only fills, runs at half the rate
BASE_WINDOW_S = 30.0
SEVERE_QUEUE_S = 0.5
MIN_HOLD_S = 1.0


@dataclass(frozen=True)
class Applied:
    """What a stream encodes with now (``bitrate_bps``: an inter-coded stream's target)."""

    level: int
    quality: int
    scale: float
    max_fps: float
    bitrate_bps: int = 0


@dataclass(frozen=True)
class Configured:
    """A camera's own settings: level 0. ``bitrate_bps`` > 0: an inter-coded stream, at most that."""

    quality: int
    scale: float
    fps: float
    bitrate_bps: int = 0


class LinkAdapter:
    """The controller of one link's cameras. Thread-safe: reports arrive on a Zenoh thread, encoders read."""

    def __init__(self, cameras: dict[str, Configured]) -> None:
        self.cameras = dict(cameras)
        self.level = 0
        self.engaged = False  # no report yet: the configured settings
        self.changes = 0
        self.queue_s = 0.0
        self._good = self._bad = 0
        self._hold_until = 0.0
        self._ages: deque[tuple[float, float, float]] = deque()  # (when, attitude p50, p95 age s)
        self._congested_at: dict[int, float] = {}  # level -> when it last congested the link
        coded = {name: c.bitrate_bps for name, c in self.cameras.items() if c.bitrate_bps > 0}
        # Inter-coded streams follow a bitrate target, not the ladder (teleview.onboard.rate_control).
        self.bitrate = BitrateController(coded) if coded else None
        self._split = self.bitrate.split() if self.bitrate else {}
        self._lock = threading.Lock()

    def split_now(self) -> dict[str, int]:
        """Each inter-coded stream's bitrate now."""
        with self._lock:
            return dict(self._split)

    def applied(self, camera: str) -> Applied:
        with self._lock:
            return self._at(camera, self.level)

    def _at(self, camera: str, level: int) -> Applied:
        base, step = self.cameras[camera], LADDER[level]
        if base.bitrate_bps > 0:  # every picture the camera takes: the bitrate is what adapts
            return Applied(level, base.quality, base.scale, LADDER[0].max_fps, self._split[camera])
        fps = min(base.fps, step.max_fps * (OMNI_RATE_SHARE if camera == "omni" and level > 0 else 1.0))
        return Applied(level, min(base.quality, step.quality), base.scale * step.scale, fps)

    def update(self, report: LinkFeedback, now: float | None = None) -> int:
        """Judge one report; the level to encode at from now."""
        now = time.monotonic() if now is None else now
        attitude = report.cameras.get("attitude")
        with self._lock:
            if not self.engaged:
                self.engaged = True
                self._step(START_LEVEL, now, 0.0, congested=False)
                return self.level
            queue = 0.0 if attitude is None else self._queueing(attitude, now)
            self.queue_s = queue
            lossy = any(cam.lost > 0 for name, cam in report.cameras.items() if name in self.cameras)
            if self.bitrate is not None:
                delivered = sum(
                    8 * cam.bytes_per_s
                    for name, cam in report.cameras.items()
                    if name in self.bitrate.max_bps
                )
                self.bitrate.update(
                    now,
                    queue_s=queue,
                    overuse=queue > QUEUE_HIGH_S,
                    at_floor=queue < QUEUE_LOW_S,
                    delivered_bps=delivered,
                    lossy=lossy,
                )
                self._split = self.bitrate.split()
            if now < self._hold_until:
                return self.level
            if queue > SEVERE_QUEUE_S:
                self._step(min(len(LADDER) - 1, self.level + 2), now, queue, congested=True)
            elif queue > QUEUE_HIGH_S or lossy:
                self._bad += 1
                self._good = 0
                if self._bad >= BAD_REPORTS_TO_DROP:
                    self._step(min(len(LADDER) - 1, self.level + 1), now, queue, congested=True)
            elif queue < QUEUE_LOW_S:
                self._good += 1
                self._bad = 0
                up = self.level - 1
                recently_failed = now - self._congested_at.get(up, -RETRY_AFTER_S) < RETRY_AFTER_S
                # Quick on a link that never congested; careful on one that has.
                needed = GOOD_REPORTS_TO_CLIMB * (2 if self._congested_at else 1)
                if self._good >= needed and self.level > 0 and not recently_failed:
                    self._step(up, now, 0.0, congested=False)
            else:
                self._good = self._bad = 0
            return self.level

    def _queueing(self, attitude: CameraFeedback, now: float) -> float:
        """How much later attitude now arrives than the link's best of the last half minute, by median
        and by p95 (each against its own best, so that steady jitter does not count)."""
        self._ages.append((now, attitude.age_p50_ms / 1000, attitude.age_p95_ms / 1000))
        while self._ages[0][0] < now - BASE_WINDOW_S:
            self._ages.popleft()
        best_p50 = min(a[1] for a in self._ages)
        best_p95 = min(a[2] for a in self._ages)
        # The p95 of a jittery link is noisier than its median: it counts at half weight.
        return max(0.0, attitude.age_p50_ms / 1000 - best_p50, (attitude.age_p95_ms / 1000 - best_p95) / 2)

    def _step(self, level: int, now: float, queue_s: float, *, congested: bool) -> None:
        if congested:
            self._congested_at[self.level] = now
        if level != self.level:
            self.changes += 1
        self.level = level
        self._good = self._bad = 0
        # What was queued at the old settings drains at the link's rate: wait for it.
        self._hold_until = now + max(MIN_HOLD_S, 2 * queue_s)
