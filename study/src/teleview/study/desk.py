"""The study's mode on the operator page (``teleview operator --study RESULTS``), an observer of the page
(:class:`teleview.operator.observer.PageObserver`): a participant (or an experimenter
on a second page) picks the task and its start, the delay the ground is set to, prediction on or off
(``P``); after a countdown each displayed composite's pose gives the red dot's place on the task plane
(the display's centre ray), scored live; when the task is done (or stopped) the page asks the
Cooper-Harper questions and the answer is recorded with the run in the results file (kept whole)."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from teleview.common.config import ConfigError, UsageError
from teleview.common.geometry import quat_from_euler
from teleview.common.study_tasks import attitude_towards, cursor_on_plane
from teleview.operator.observer import PageObserver
from teleview.study.protocol import Protocol, load_protocol
from teleview.study.results import ResultsError, read_results, write_results
from teleview.study.scoring import RunResult, score_acquisition, score_tracking
from teleview.study.session import SessionCase, calibration_outcome, next_case

if TYPE_CHECKING:
    from teleview.common.messages import CompositeHeader

COUNTDOWN_S = 3.0
NS = 1_000_000_000


@dataclass
class PageRun:
    """One run on one page: its condition, its phase, the dot's path (t s from the start, u, v in m)."""

    task: str
    start: str
    delay_s: float
    prediction: bool
    phase: str = "countdown"  # countdown | running | rating | saved
    go_at: float = 0.0  # monotonic: when the countdown ends
    t0_ns: int | None = None
    path: list[tuple[float, float, float]] = field(default_factory=list)
    result: RunResult | None = None
    case: SessionCase | None = None  # a session's (``teleview study run``)


class StudyDesk:
    """The study's side of the operator page: the protocol's tasks, the results file, the participant."""

    def __init__(
        self,
        protocol: Protocol,
        results: Path,
        participant: str,
        *,
        session: bool = False,
        order: int | None = None,
    ) -> None:
        """``session``: the protocol's cases in the participant's order (the protocol's row ``order``),
        each one's delay and prediction set by the desk and hidden from the page (``teleview study
        run``); otherwise the page picks."""
        self.protocol, self.results, self.participant = protocol, results, participant
        self.session, self.order = session, order
        self.tracking, self.acquisition = protocol.tasks()
        self.distance_m = protocol.settings().distance_m
        self.focal_px = 1.0e-3 * protocol.settings().zoom_mm / 3.0e-6  # the rig's PTZ: 3 µm pixels
        self.recorded = len(read_results(results))

    def hello(self) -> dict[str, Any]:
        hello = {"type": "study", "participant": self.participant, "runs": self.recorded}
        if not self.session:
            return hello | {"delays": list(self.protocol.delays_s)}
        return hello | {"session": True, "next": self.next_label()}

    def next_label(self) -> str | None:
        """The session's next case as the participant is told it (None: the session is complete)."""
        case = next_case(self.protocol, self.participant, read_results(self.results), self.order)
        return None if case is None else case.label()

    def start(self, msg: dict[str, Any], prediction: bool) -> PageRun:
        if self.session:
            case = next_case(self.protocol, self.participant, read_results(self.results), self.order)
            if case is None:
                raise ValueError("the session is complete: every case is recorded")
            c = case.condition
            return PageRun(
                c.task, c.start, c.delay_s, c.prediction, go_at=time.monotonic() + COUNTDOWN_S, case=case
            )
        task = str(msg.get("task", "tracking"))
        if task not in ("tracking", "acquisition"):
            raise ValueError(f"no task {task!r}")
        start = str(msg.get("start", "left")) if task == "acquisition" else ""
        return PageRun(
            task, start, float(msg.get("delay_s", 0.0)), prediction, go_at=time.monotonic() + COUNTDOWN_S
        )

    def start_attitude(self, run: PageRun) -> tuple[float, float]:
        """Where the gimbal is sent before the countdown ends: the task's start (degrees)."""
        uv = self.tracking.start() if run.task == "tracking" else self.acquisition.start(run.start)
        return attitude_towards(uv, self.distance_m)

    def on_meta(self, meta: dict[str, Any], run: PageRun | None, header: CompositeHeader) -> None:
        """A frame's metadata for the page: the run's state added; in a session, what would tell the
        participant the delay or the prediction taken out."""
        if run is not None:
            meta["study"] = self.on_frame(run, header.yaw_deg, header.pitch_deg, header.display_ns)
        if self.session:
            for hidden in ("contentAgeMs", "predicting", "view", "stale", "omniFraction", "emptyFraction"):
                meta.pop(hidden, None)

    def on_frame(self, run: PageRun, yaw_deg: float, pitch_deg: float, display_ns: int) -> dict[str, Any]:
        """A composite shown on the page: the dot's place logged while running; the live state for it."""
        if run.phase == "countdown" and time.monotonic() >= run.go_at:
            run.phase, run.t0_ns = "running", display_ns
        if run.phase == "running" and run.t0_ns is not None:
            q = quat_from_euler(math.radians(yaw_deg), math.radians(pitch_deg))
            u, v = cursor_on_plane(q, self.distance_m)
            run.path.append(((display_ns - run.t0_ns) / NS, float(u), float(v)))
            result = self._score(run)
            limit = 1.5 * (
                self.tracking.adequate_s if run.task == "tracking" else self.acquisition.adequate_s
            )
            if result.completed or run.path[-1][0] >= limit or math.isnan(u):
                self.finish(run)
            return self.state(run, result)
        return self.state(run, run.result)

    def _score(self, run: PageRun) -> RunResult:
        if run.task == "tracking":
            return score_tracking(self.tracking, run.path, 0, self.distance_m, self.focal_px)
        return score_acquisition(self.acquisition, run.path, 0)

    def finish(self, run: PageRun) -> None:
        """The run ends (done, out of time, or stopped): scored, and the page asks for the rating."""
        if run.phase in ("countdown", "running"):
            run.result = self._score(run)
            run.phase = "rating"

    def rate(self, run: PageRun, rating: int, answers: list[str]) -> int:
        """The participant's Cooper-Harper rating recorded with the run; the runs now in the file."""
        if run.phase != "rating" or run.result is None:
            raise ValueError("no finished run to rate")
        if not 1 <= rating <= 10:
            raise ValueError(f"a Cooper-Harper rating is 1-10, got {rating}")
        result = run.result
        result.rating, result.operator, result.delay_s = rating, self.participant, run.delay_s
        result.prediction, result.start = run.prediction, run.start
        record = result.record(with_path=True) | {"answers": answers, "source": "page"}
        if run.case is not None:
            record |= run.case.fields()
        records = [*read_results(self.results), record]
        write_results(self.results, records)
        run.phase, self.recorded = "saved", len(records)
        return self.recorded

    def saved(self, run: PageRun) -> dict[str, Any]:
        """What the page is told once a run is recorded: in a session, an example's baseline rating and
        the next case (and after the checks, how the calibration went)."""
        answer: dict[str, Any] = {
            "type": "study-saved",
            "runs": self.recorded,
            "rating": run.result.rating if run.result else None,
        }
        if run.case is None:
            return answer
        if run.case.phase == "example":
            answer["baseline"] = run.case.baseline
        if run.case.phase == "check" and run.case.number == run.case.of:
            answer["calibration"] = calibration_outcome(
                self.protocol, read_results(self.results), self.participant
            )
        return answer | {"next": self.next_label()}

    def message(
        self, run: PageRun | None, msg: dict[str, Any], prediction: bool
    ) -> tuple[PageRun | None, dict[str, Any], tuple[float, float] | None]:
        """A page's study message (start, stop, rate): the page's run after it, the answer to send, and
        the attitude to send the gimbal to (a run's start), if any; ValueError for a bad one."""
        kind = msg.get("type")
        if kind == "study-start":
            run = self.start(msg, prediction)
            return run, {"type": "study-state", **self.state(run, None)}, self.start_attitude(run)
        if run is None:
            raise ValueError("no run on this page: start one")
        if kind == "study-stop":
            self.finish(run)
            return run, {"type": "study-state", **self.state(run, run.result)}, None
        if kind == "study-rate":
            self.rate(run, int(msg.get("rating", 0)), [str(a) for a in msg.get("answers", [])])
            return run, self.saved(run), None
        raise ValueError(f"no study message {kind!r}")

    @staticmethod
    def state(run: PageRun, result: RunResult | None) -> dict[str, Any]:
        out: dict[str, Any] = {"phase": run.phase, "task": run.task, "start": run.start}
        if run.phase == "countdown":
            out["countdown_s"] = round(max(0.0, run.go_at - time.monotonic()), 1)
        if result is not None:
            out |= {
                "time_s": round(result.time_s, 2),
                "error_px2": None if result.error_area_px2 is None else round(result.error_area_px2, 1),
                "completed": result.completed,
                "desired_met": result.desired_met,
                "adequate_met": result.adequate_met,
                "points": len(run.path),
            }
        return out


def page_observer(args: argparse.Namespace) -> PageObserver | None:
    """The desk ``teleview operator --study RESULTS`` (or ``teleview study run``) asks for, or None
    (the entry point ``teleview.page_observers``); a bad protocol or results file is a usage error."""
    results = args.results if args.session else args.study
    if results is None:
        return None
    try:
        protocol = load_protocol(args.protocol)
        return StudyDesk(protocol, Path(results), args.participant, session=args.session, order=args.order)
    except (ConfigError, ResultsError) as exc:
        raise UsageError(str(exc)) from None
