"""The study's protocol file: the conditions, the two tasks' geometry, the simulated rig's clock and the
simulated operators (the default is seed 000's protocol, ``protocol.yaml`` beside this module); and the
runs it makes for one participant, in a balanced random order."""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import msgspec
import numpy as np

from teleview.common.config import load_yaml
from teleview.common.study_tasks import AcquisitionTask, TrackingTask
from teleview.study.operators import OperatorModel
from teleview.study.simulate import Condition, SimSettings

Positive = Annotated[float, msgspec.Meta(gt=0)]


class TrackingSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    levels: tuple[float, ...] = TrackingTask.levels
    half_length_m: Positive = TrackingTask.half_length_m
    desired_m: Positive = TrackingTask.desired_m
    adequate_m: Positive = TrackingTask.adequate_m
    desired_s: Positive = TrackingTask.desired_s
    adequate_s: Positive = TrackingTask.adequate_s


class AcquisitionSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    radius_m: Positive = AcquisitionTask.radius_m
    desired_m: Positive = AcquisitionTask.desired_m
    adequate_m: Positive = AcquisitionTask.adequate_m
    dwell_s: Positive = AcquisitionTask.dwell_s
    start_offset_m: tuple[float, float] = AcquisitionTask.start_offset_m
    desired_s: Positive = AcquisitionTask.desired_s
    adequate_s: Positive = AcquisitionTask.adequate_s


class SimSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    distance_m: Positive = SimSettings.distance_m
    camera_hz: Positive = SimSettings.camera_hz
    display_hz: Positive = SimSettings.display_hz
    zoom_mm: Positive = SimSettings.zoom_mm


class OperatorSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    name: str
    kind: Literal["crossover", "move-and-wait"] = "crossover"
    omega_max: Positive = 3.0
    phase_margin_deg: Annotated[float, msgspec.Meta(gt=0, lt=90)] = 40.0
    reaction_s: Annotated[float, msgspec.Meta(ge=0)] = 0.2
    pace_deg_s: Positive = 2.5
    remnant: Annotated[float, msgspec.Meta(ge=0)] = 0.1
    move_deg: Positive = 2.0
    still_px: Positive = 0.3


Rating = Annotated[int, msgspec.Meta(ge=1, le=10)]


class CalibrationCase(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A rater-calibration case: a run's condition and its baseline Cooper-Harper rating."""

    task: Literal["tracking", "acquisition"]
    delay_s: Annotated[float, msgspec.Meta(ge=0, le=10)]
    prediction: bool
    rating: Rating
    start: Literal["left", "right", ""] = ""

    def condition(self) -> Condition:
        start = (self.start or "left") if self.task == "acquisition" else ""
        return Condition(self.task, self.delay_s, self.prediction, start)


class CalibrationSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The rater calibration before a participant's runs (seed 000 §VII): the examples, each one's baseline
    rating shown after the participant has flown and rated it; then the checks, rated blind; proficient
    when every check's rating is within ``within`` of its baseline, otherwise ``more_examples`` and the
    checks again (at most ``rounds`` times)."""

    examples: tuple[CalibrationCase, ...] = ()
    checks: tuple[CalibrationCase, ...] = ()
    more_examples: tuple[CalibrationCase, ...] = ()
    within: Annotated[int, msgspec.Meta(ge=0, le=9)] = 1
    rounds: Annotated[int, msgspec.Meta(ge=1, le=5)] = 2


class Protocol(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    delays_s: tuple[Positive, ...] = (0.5, 1.0, 1.5)
    seed: int = 1
    tracking: TrackingSpec = TrackingSpec()
    acquisition: AcquisitionSpec = AcquisitionSpec()
    sim: SimSpec = SimSpec()
    operators: tuple[OperatorSpec, ...] = ()
    calibration: CalibrationSpec = CalibrationSpec()

    def tasks(self) -> tuple[TrackingTask, AcquisitionTask]:
        return (
            TrackingTask(**msgspec.structs.asdict(self.tracking)),
            AcquisitionTask(**msgspec.structs.asdict(self.acquisition)),
        )

    def settings(self) -> SimSettings:
        return dataclasses.replace(SimSettings(), **msgspec.structs.asdict(self.sim))

    def models(self) -> list[OperatorModel]:
        return [OperatorModel(**msgspec.structs.asdict(o)) for o in self.operators]

    def conditions(self, participant: str, order: int | None = None) -> list[Condition]:
        """One participant's runs: tracking then acquisition at each case (delay x prediction), the cases
        in row ``order`` of a balanced Latin square (Williams 1949: each case follows each other case
        once over the rows), the acquisition's two starts in a random order of the participant's own.
        Participants given rows 0, 1, ... in turn are balanced; without ``order`` the row comes from the
        protocol's seed and the name."""
        cases = [(d, p) for d in self.delays_s for p in (True, False)]
        rng = np.random.default_rng([self.seed, *participant.encode()])
        rows = williams_rows(len(cases))
        row = int(rng.integers(rows)) if order is None else order % rows
        runs = []
        for i in williams_row(len(cases), row):
            delay, prediction = cases[int(i)]
            runs.append(Condition("tracking", delay, prediction))
            starts = ["left", "right"] if rng.random() < 0.5 else ["right", "left"]
            runs += [Condition("acquisition", delay, prediction, start) for start in starts]
        return runs


def williams_rows(n: int) -> int:
    """How many rows a Williams design for ``n`` conditions has: ``n`` when even, ``2n`` when odd."""
    return n if n % 2 == 0 else 2 * n


def williams_row(n: int, row: int) -> list[int]:
    """Row ``row`` of a Williams design for ``n`` conditions: 0, 1, n-1, 2, n-2, ... shifted by ``row``
    (for an even ``n`` its ``n`` rows are balanced for the case before; an odd ``n`` needs the rows
    mirrored too: rows ``n..2n-1``)."""
    first = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    shifted = [(c + row) % n for c in first]
    return shifted[::-1] if row >= n else shifted


DEFAULT = "protocol.yaml"


def load_protocol(path: str | Path | None) -> Protocol:
    """The protocol in ``path``, or seed 000's (``protocol.yaml`` beside this module)."""
    if path is None:
        with resources.as_file(resources.files("teleview.study").joinpath(DEFAULT)) as default:
            return load_yaml(default, Protocol)
    return load_yaml(path, Protocol)
