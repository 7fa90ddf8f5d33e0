"""The bitrate of the inter-coded streams, from what the ground reports it received.

The shape is the delay-based half of Google Congestion Control for WebRTC (Holmer et al., "A Google
Congestion Control Algorithm for Real-Time Communication", IETF draft, 2016): the signal is the rise of
the one-way queueing delay (here the attitude samples' age over their best, as the JPEG ladder already
measures it), not loss; on overuse the target drops at once to :data:`DECREASE` x the rate the ground
says it received, then holds while the queue built drains; while the delay stays at its floor it grows
by :data:`GROWTH_PER_S` a second, multiplicatively (GCC's 8 %/s); in between it holds. GCC over BBR:
BBR needs the bottleneck's bandwidth and round trip from every packet's acknowledgement, which a
publisher on Zenoh does not see; GCC needs only what the ground already reports twice a second, and
reacts to a radio's queue before it overflows. Loss (gaps in the frame numbers) counts as overuse too.

Overuse must last :data:`OVERUSE_REPORTS` reports in a row (GCC too waits for the signal to persist
before it calls overuse): one late report, a keyframe's burst or a busy host's pause, does not cut, and a
cut lands at the rate the link carries rather than at what a moment's burst left. Loss, or a queue above
:data:`SEVERE_QUEUE_S`, cuts at once.

The budget goes to the PTZ first: the omni stream gets :data:`OMNI_SHARE` of it, or what the PTZ cannot
use below its own maximum, whichever is more, within its own maximum.
"""

from __future__ import annotations

from dataclasses import dataclass

DECREASE = 0.85
GROWTH_PER_S = 0.08
#: The least total target: a picture every few seconds still gets through a very poor link.
MIN_TOTAL_BPS = 150_000
#: Where the target starts when the first report comes: this share of the streams' maxima.
START_SHARE = 0.5
OMNI_SHARE = 0.2
OVERUSE_REPORTS = 2
SEVERE_QUEUE_S = 0.1


@dataclass
class BitrateController:
    """The total target of the coded streams and its split; ``update`` with each report."""

    max_bps: dict[str, int]
    target_bps: float = 0.0
    hold_until: float = 0.0
    last_s: float | None = None
    decreases: int = 0
    overuse_run: int = 0  # overuse reports in a row

    def __post_init__(self) -> None:
        self.target_bps = max(MIN_TOTAL_BPS, START_SHARE * sum(self.max_bps.values()))

    @property
    def ceiling_bps(self) -> int:
        return sum(self.max_bps.values())

    def update(
        self,
        now_s: float,
        *,
        queue_s: float,
        overuse: bool,
        at_floor: bool,
        delivered_bps: float,
        lossy: bool = False,
    ) -> float:
        """One report: ``overuse`` (queueing above the high mark) in :data:`OVERUSE_REPORTS` reports in a
        row, ``lossy`` (frames lost) or a severe queue cuts; ``at_floor`` (the queueing delay at its floor)
        grows; ``delivered_bps``: what the ground received of these streams."""
        dt = 0.0 if self.last_s is None else max(0.0, min(now_s - self.last_s, 2.0))
        self.last_s = now_s
        self.overuse_run = self.overuse_run + 1 if overuse else 0
        if lossy or queue_s > SEVERE_QUEUE_S or self.overuse_run >= OVERUSE_REPORTS:
            if now_s >= self.hold_until:
                cut = DECREASE * delivered_bps if delivered_bps > 0 else DECREASE * self.target_bps
                self.target_bps = max(MIN_TOTAL_BPS, min(self.target_bps, cut))
                self.decreases += 1
                self.hold_until = now_s + max(1.0, 2 * queue_s)  # what was queued drains first
        elif now_s >= self.hold_until and at_floor:
            self.target_bps = min(self.ceiling_bps, self.target_bps * (1 + GROWTH_PER_S) ** dt)
        return self.target_bps

    def split(self) -> dict[str, int]:
        """Each coded stream's share of the target: the PTZ first."""
        total = self.target_bps
        if set(self.max_bps) != {"ptz", "omni"}:
            return {name: round(min(cap, total)) for name, cap in self.max_bps.items()}
        ptz_max, omni_max = self.max_bps["ptz"], self.max_bps["omni"]
        omni = min(omni_max, max(OMNI_SHARE * total, total - ptz_max))
        return {"ptz": round(min(ptz_max, total - omni)), "omni": round(omni)}
