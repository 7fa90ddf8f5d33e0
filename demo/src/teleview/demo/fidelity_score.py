"""Scoring a :class:`~teleview.demo.bench_fidelity.Recording`: each published view against the truth, and
against its offline twin.

The truth of a view is the simulator's exact render at its display time: the gimbal's true attitude
then (each PTZ frame's header carries the simulator's pointing; between frames, slerp), at the view's
zoom and size. The offline twin is the same compositor given the very attitudes the ground used (the
header's display and capture attitudes) and the same frames uncompressed: the simulator's render at the
frame's true pointing. The gap between the live view and its twin is what the live path costs: the
codecs, the link, the decoders and the composite's own JPEG. Each view is scored over the whole picture
and over each region of its predictive composite (PTZ footprint, omni fill, seam band); a delayed view
is split by the regions of the composite made beside it. The body holds still (the simulated vehicle's
default), so the omni's truth is one render.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from teleview.common import messages
from teleview.common.images import Image
from teleview.common.rig import RigConfig
from teleview.demo.bench_fidelity import Recording, Segment
from teleview.ground.compositor import Compositor, Frame
from teleview.ground.history import AttitudeHistory
from teleview.ground.regions import NAMES
from teleview.ground.video_decoder import StreamDecoder
from teleview.sim.render import render_omni, render_omni_fast, render_ptz, render_ptz_fast
from teleview.sim.world import World

REGIONS = ("all", "ptz", "omni", "seam")
#: A region smaller than this share of a view is not scored in it (a few pixels say nothing).
MIN_COVERAGE = 0.005
#: The still omni picture's bar: this PSNR (dB) against the truth at its own resolution.
OMNI_STILL_DB = 30.0


@dataclass(frozen=True)
class FidelityRow:
    """One view, motion and delay's figures in one region (``--json``'s ``runs``)."""

    profile: str
    delay_s: float
    motion: str
    view: str
    region: str
    psnr_p50: float
    psnr_p5: float
    offline_p50: float
    coverage: float
    views: int


@dataclass(frozen=True)
class OmniStill:
    """The omni picture as the ground holds it, body still: when it first reached the bar after the
    first keyframe and after the asked-for one (s), and the least it scored after each."""

    first_keyframe_s: float | None
    requested_keyframe_s: float | None
    least_after_db: float | None
    final_db: float | None
    scores: list[tuple[float, float]]  # (capture time from the first keyframe, s; PSNR dB)


def masked_psnr(a: Image, b: Image, mask: NDArray[np.bool_] | None) -> float:
    """PSNR (dB) of ``a`` against ``b`` over the pixels of ``mask`` (all of them if None)."""
    diff = a.astype(np.float32) - b.astype(np.float32)
    sq = (diff * diff).sum(axis=2)
    mse = float(sq.mean() if mask is None else sq[mask].mean()) / 3.0
    return 99.0 if mse <= 1e-10 else 10.0 * math.log10(255.0**2 / mse)


class Truth:
    """The simulated rig's true views: the PTZ at any time of the recording, the omni (body still)."""

    def __init__(self, world: World, rig: RigConfig, ptz: list[messages.FrameHeader]) -> None:
        self.world, self.rig, self.model = world, rig, rig.ptz.model()
        self.pointing = AttitudeHistory(duration_s=3600.0, max_extrapolation_s=0.0)
        self.frames: dict[int, messages.FrameHeader] = {}  # by number: the picture (not its repeats)
        for h in ptz:
            if h.sim_q is not None:
                self.pointing.add(h.capture_ns, h.sim_q)
                if not h.repeat or h.seq not in self.frames:
                    self.frames[h.seq] = h
        self._rendered: dict[int, Image] = {}
        omni = rig.omni
        self.omni_exact = render_omni(world, omni.camera(), omni.r_bo(), omni.t_bo())
        self.omni_sent = render_omni_fast(world, omni.camera(), omni.r_bo(), omni.t_bo())  # as onboard

    def covers(self, t_ns: int) -> bool:
        return len(self.pointing) > 1 and self.pointing.oldest_ns <= t_ns <= self.pointing.newest_ns

    def view(self, t_ns: int, zoom_mm: float, size: tuple[int, int]) -> Image:
        """The exact PTZ render at the true attitude at ``t_ns``."""
        return render_ptz(self.world, self.model, self.pointing.at(t_ns), zoom_mm, size=size)

    def ptz_frame(self, seq: int) -> messages.FrameHeader | None:
        """The PTZ picture numbered ``seq`` (a view's header names it; its capture time is on the
        ground's clock, which the clock mapping puts off the drone's by up to the link's jitter)."""
        return self.frames.get(seq)

    def ptz_sent(self, frame: messages.FrameHeader) -> Image:
        """The PTZ picture the camera rendered (as the onboard simulator does), before any coding."""
        key = frame.seq
        if key not in self._rendered:
            if len(self._rendered) > 64:
                self._rendered.pop(next(iter(self._rendered)))
            q = np.array(frame.sim_q)
            self._rendered[key] = render_ptz_fast(self.world, self.model, q, frame.focal_mm or 5.0)
        return self._rendered[key]


@dataclass
class Scored:
    """One view's PSNR live and offline in each region it has, and each region's share of it."""

    segment: Segment
    view: str
    live: dict[str, float]
    offline: dict[str, float]
    coverage: dict[str, float]


class Scorer:
    """Scores views in the order they were made; keeps the twin compositor's gain across them, as the
    ground's compositor keeps its own."""

    def __init__(self, truth: Truth, rig: RigConfig) -> None:
        self.truth, self.compositor = truth, Compositor(rig)
        self._labels: dict[int, NDArray[np.uint8]] = {}  # by attitude sample: the composite's regions

    def twin(
        self, h: messages.CompositeHeader, size: tuple[int, int]
    ) -> tuple[Image, NDArray[np.uint8]] | None:
        """The offline twin of a view and the regions of the predictive composite at its time."""
        frame = self.truth.ptz_frame(h.ptz_seq)
        if frame is None or h.q_display is None or h.q_capture is None:
            return None
        ptz = Frame(self.truth.ptz_sent(frame), h.ptz_capture_ns, frame.focal_mm)
        shown_ns = h.display_ns + h.ahead_ns
        if h.view == "delayed":
            labels = self._labels.get(h.attitude_seq)
            if labels is None:
                return None
            image = cv2.resize(ptz.image, size, interpolation=cv2.INTER_AREA)
            return np.asarray(image, np.uint8), labels
        history = AttitudeHistory(duration_s=60.0, max_extrapolation_s=0.0)
        history.add(h.ptz_capture_ns, h.q_capture)
        history.add(max(shown_ns, h.ptz_capture_ns + 1), h.q_display)
        omni = None if h.omni_capture_ns is None else Frame(self.truth.omni_sent, h.omni_capture_ns)
        out = self.compositor.compose(
            mode="predictive",
            ptz=ptz,
            omni=omni,
            gimbal=history,
            display_ns=shown_ns,
            size=size,
            zoom_mm=h.zoom_mm,
        )
        labels = self.compositor.regions(size)
        self._labels[h.attitude_seq] = labels  # the delayed view made beside it comes next
        while len(self._labels) > 8:
            self._labels.pop(next(iter(self._labels)))
        return out.image, labels

    def score(self, jpeg: bytes, h: messages.CompositeHeader, segment: Segment) -> Scored | None:
        size = (h.width, h.height)
        twin = self.twin(h, size)
        shown_ns = h.display_ns + h.ahead_ns
        if twin is None or not self.truth.covers(shown_ns):
            return None
        image, labels = twin
        live = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        if live is None or live.shape[:2] != (h.height, h.width):
            return None
        truth = self.truth.view(shown_ns, h.zoom_mm or 5.0, size)
        scored = Scored(segment, h.view, {}, {}, {})
        for region, mask in _masks(labels):
            share = 1.0 if mask is None else float(mask.mean())
            if share < MIN_COVERAGE:
                continue
            scored.coverage[region] = share
            scored.live[region] = masked_psnr(np.asarray(live, np.uint8), truth, mask)
            scored.offline[region] = masked_psnr(image, truth, mask)
        return scored


def _masks(labels: NDArray[np.uint8]) -> Iterator[tuple[str, NDArray[np.bool_] | None]]:
    yield "all", None
    for label, name in NAMES.items():
        yield name, labels == label


def segment_of(segments: Iterable[Segment], t_ns: int) -> Segment | None:
    return next((s for s in segments if s.start_ns <= t_ns < s.end_ns), None)


def score_views(recording: Recording, truth: Truth, rig: RigConfig, *, progress: bool = True) -> list[Scored]:
    """Every view the recording kept that falls in a segment of the script."""
    scorer = Scorer(truth, rig)
    views = sorted(recording.views, key=lambda v: (v[1].attitude_seq, v[1].view == "delayed", v[1].seq))
    out = []
    for jpeg, h in tqdm(
        views, desc="bench fidelity: scoring", disable=not progress, file=sys.stderr, mininterval=5.0
    ):
        segment = segment_of(recording.segments, h.display_ns + h.ahead_ns)
        if segment is not None and (scored := scorer.score(jpeg, h, segment)) is not None:
            out.append(scored)
    return out


def summarize(profile: str, scored: list[Scored]) -> list[FidelityRow]:
    """p50 and p5 of each (delay, motion, view, region), beside the offline twin's p50."""
    groups: dict[tuple[float, str, str, str], list[Scored]] = {}
    for s in scored:
        for region in s.live:
            groups.setdefault((s.segment.delay_s, s.segment.motion, s.view, region), []).append(s)
    rows = []
    for (delay, motion, view, region), items in sorted(groups.items()):
        live = [s.live[region] for s in items]
        rows.append(
            FidelityRow(
                profile=profile,
                delay_s=delay,
                motion=motion,
                view="predictive" if view == "composite" else view,
                region=region,
                psnr_p50=round(float(np.percentile(live, 50)), 2),
                psnr_p5=round(float(np.percentile(live, 5)), 2),
                offline_p50=round(float(np.percentile([s.offline[region] for s in items], 50)), 2),
                coverage=round(float(np.mean([s.coverage[region] for s in items])), 3),
                views=len(items),
            )
        )
    return rows


def omni_still(recording: Recording, truth: Truth) -> OmniStill:
    """The omni stream as sent, decoded in order as the ground decodes it, each picture scored against
    the exact render at its own resolution."""
    decoder = StreamDecoder("omni", lambda _reason: None)
    scores: list[tuple[int, float]] = []
    last: float | None = None
    for h, data in recording.omni:
        if h.repeat:
            if last is not None and decoder.shows(h.seq):
                scores.append((h.capture_ns, last))
            continue
        picture = decoder.feed(h, data, size=(h.width, h.height))
        if picture is not None:
            exact = truth.omni_exact
            if picture.shape[:2] != exact.shape[:2]:
                exact = np.asarray(cv2.resize(exact, (h.width, h.height), interpolation=cv2.INTER_AREA))
            last = float(cv2.PSNR(picture, exact))
            scores.append((h.capture_ns, last))
    first_key = next((h.capture_ns for h, _ in recording.omni if h.keyframe and not h.repeat), None)
    if first_key is None or not scores:
        return OmniStill(None, None, None, None, [])
    marks = [first_key, *recording.keyframe_ns[:1]]
    reached = [_reached(scores, t) for t in marks]
    # Once at the bar it stays there: from each mark's reaching until the next mark (a new keyframe
    # starts over, and has its own 2 s).
    ends = [*marks[1:], scores[-1][0] + 1]
    after = [
        p
        for mark, got, end in zip(marks, reached, ends, strict=True)
        if got is not None
        for t, p in scores
        if mark + got * 1e9 <= t < end
    ]
    return OmniStill(
        first_keyframe_s=reached[0],
        requested_keyframe_s=reached[1] if len(reached) > 1 else None,
        least_after_db=round(min(after), 2) if after else None,
        final_db=round(scores[-1][1], 2),
        scores=[(round((t - first_key) / 1e9, 3), round(p, 2)) for t, p in scores],
    )


def _reached(scores: list[tuple[int, float]], since_ns: int) -> float | None:
    """Seconds from ``since_ns`` until a picture captured after it scored the bar."""
    return next(((t - since_ns) / 1e9 for t, p in scores if t >= since_ns and p >= OMNI_STILL_DB), None)


def as_json(rows: list[FidelityRow], still: dict[str, OmniStill]) -> dict[str, object]:
    return {"runs": [asdict(r) for r in rows], "omni_still": {k: asdict(v) for k, v in still.items()}}
