"""One participant's session (``teleview study run``): the rater calibration, then the protocol's runs in
the participant's own order, each case's delay and prediction set for the participant and never shown.

The calibration (seed 000 §VII) is the protocol's examples, each flown and rated and then its baseline
rating shown; then its checks, rated without the baselines. A participant whose every check is within
``within`` of its baseline is proficient; otherwise the protocol's further examples follow and the checks
again, for at most ``rounds`` rounds (then the runs follow anyway, the participant marked not proficient).

What comes next follows from the runs already in the results file, so a session that crashed goes on
where it stopped."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from teleview.study.protocol import CalibrationCase, Protocol
from teleview.study.simulate import Condition

PHASES = ("example", "check", "run")


@dataclass(frozen=True)
class SessionCase:
    """A case the session asks for: its phase, where it stands, its condition, a calibration case's
    baseline rating."""

    phase: str  # example | check | run
    number: int  # within its phase (and round), from 1
    of: int
    round: int  # the calibration's round (1, 2, ...); 0 for a protocol run
    condition: Condition
    baseline: int | None = None

    def label(self) -> str:
        """What the participant is told: the phase and the task, never the delay or the prediction."""
        task = self.condition.task
        if self.phase == "run":
            return f"run {self.number} of {self.of}: {task}"
        return f"calibration {self.phase} {self.number} of {self.of}: {task}"

    def fields(self) -> dict[str, Any]:
        """What a results record keeps of the case."""
        return {"phase": self.phase, "round": self.round, "baseline": self.baseline}


def proficient(ratings: Sequence[int], checks: Sequence[CalibrationCase], within: int) -> bool:
    """Every check rated within ``within`` of its baseline."""
    return len(ratings) == len(checks) and all(
        abs(r - c.rating) <= within for r, c in zip(ratings, checks, strict=True)
    )


def _calibration(protocol: Protocol, done: Sequence[dict[str, Any]]) -> Iterator[SessionCase]:
    cal, at = protocol.calibration, 0
    examples = cal.examples
    for rnd in range(1, cal.rounds + 1):
        for k, c in enumerate(examples):
            yield SessionCase("example", k + 1, len(examples), rnd, c.condition(), c.rating)
        at += len(examples)
        for k, c in enumerate(cal.checks):
            yield SessionCase("check", k + 1, len(cal.checks), rnd, c.condition(), c.rating)
        rated = [int(r["rating"]) for r in done[at : at + len(cal.checks)]]
        at += len(cal.checks)
        if not cal.checks or not cal.more_examples or proficient(rated, cal.checks, cal.within):
            return  # proficient (or nothing more to show): the protocol's runs
        examples = cal.more_examples


def cases(
    protocol: Protocol, participant: str, done: Sequence[dict[str, Any]], order: int | None = None
) -> Iterator[SessionCase]:
    """The session's cases in order (the runs in the protocol's row ``order``); a decision (proficient or
    not) is read from ``done``, the session's runs so far, when the cases before it are there."""
    yield from _calibration(protocol, done)
    runs = protocol.conditions(participant, order)
    for k, condition in enumerate(runs):
        yield SessionCase("run", k + 1, len(runs), 0, condition)


def session_records(records: Sequence[dict[str, Any]], participant: str) -> list[dict[str, Any]]:
    """The participant's session runs in a results file, in the order they were flown."""
    return [r for r in records if r.get("operator") == participant and r.get("phase") in PHASES]


def next_case(
    protocol: Protocol, participant: str, records: Sequence[dict[str, Any]], order: int | None = None
) -> SessionCase | None:
    """The case after those already in ``records`` (None: the session is complete)."""
    done = session_records(records, participant)
    for k, case in enumerate(cases(protocol, participant, done, order)):
        if k == len(done):
            return case
    return None


def calibration_outcome(protocol: Protocol, records: Sequence[dict[str, Any]], participant: str) -> str:
    """How the calibration went, for the experimenter: proficient in which round, or not."""
    done = session_records(records, participant)
    cal = protocol.calibration
    for rnd in range(1, cal.rounds + 1):
        rated = [int(r["rating"]) for r in done if r["phase"] == "check" and r.get("round") == rnd]
        if len(rated) < len(cal.checks):
            return "calibration under way" if rnd == 1 else f"round {rnd - 1} not proficient: more examples"
        if proficient(rated, cal.checks, cal.within):
            return f"proficient in round {rnd}"
        if rnd == cal.rounds or not cal.more_examples:
            break
    return f"not proficient: the checks were not all within {cal.within} of their baselines"
