"""The study's parts on their own: the tasks' geometry and pictures, the dot on the plane, the scores
(error area, dwell, the bounds, the Cooper-Harper tree), what a simulated operator sees, the protocol's
balanced order, and the results file kept whole."""

from __future__ import annotations

import itertools
import json
import math
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from teleview.common.geometry import quat_from_euler
from teleview.common.study_tasks import (
    AcquisitionTask,
    TrackingTask,
    acquisition_picture,
    attitude_towards,
    cursor_on_plane,
    tracking_picture,
)
from teleview.study.operators import Operator, OperatorModel, find_blue
from teleview.study.protocol import load_protocol, williams_row, williams_rows
from teleview.study.results import ResultsError, read_results, write_results
from teleview.study.scoring import cooper_harper, score_acquisition, score_tracking
from teleview.study.session import SessionCase, calibration_outcome, next_case

TRACK = TrackingTask()
BULLSEYE = AcquisitionTask()


def test_the_dot_meets_the_plane_where_the_gimbal_points() -> None:
    for uv in ((0.0, 0.0), (0.8, -0.3), (-1.1, 0.2)):
        yaw, pitch = attitude_towards(uv, 3.0)
        got = cursor_on_plane(quat_from_euler(math.radians(yaw), math.radians(pitch)), 3.0)
        assert got == pytest.approx(uv, abs=1e-9)
    assert np.isnan(cursor_on_plane(quat_from_euler(math.pi, 0.0), 3.0)).all()  # looking away


def test_the_lines_deviation_counts_its_steps() -> None:
    edges = np.linspace(-TRACK.half_length_m, TRACK.half_length_m, len(TRACK.levels) + 1)
    on_step = (edges[1], (TRACK.levels[0] + TRACK.levels[1]) / 2)  # halfway up the first step
    assert TRACK.deviation(np.array([on_step, (0.5 * (edges[0] + edges[1]), TRACK.levels[0] + 0.05)])) == (
        pytest.approx([0.0, 0.05])
    )


def test_the_tracking_error_is_the_area_outside_the_desired_band() -> None:
    """A path 0.1 m below the first stretch's level over 0.2 m of it: (0.1 - 0.04) x 0.2 m² outside."""
    u = np.linspace(-1.1, -0.9, 201)
    path = [(float(i) * 0.1, float(x), TRACK.levels[0] + 0.1) for i, x in enumerate(u)]
    result = score_tracking(TRACK, path, reversals=0, distance_m=3.0, focal_px=1666.67)
    assert result.error_area_m2 == pytest.approx((0.1 - TRACK.desired_m) * 0.2, rel=1e-6)
    assert result.error_area_px2 == pytest.approx(result.error_area_m2 * (1666.67 / 3.0) ** 2)
    assert not result.completed and not result.desired_met and result.rating >= 7


def test_a_path_along_the_line_meets_the_desired_bounds() -> None:
    corners = TRACK.corners()
    steps = np.linspace(0, 1, 400)
    length = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(corners, axis=0), axis=1))])
    along = np.column_stack([np.interp(steps * length[-1], length, corners[:, i]) for i in (0, 1)])
    path = [(20.0 * s, float(u), float(v) + 0.01) for s, (u, v) in zip(steps, along, strict=True)]
    result = score_tracking(TRACK, path, reversals=3, distance_m=3.0, focal_px=1666.67)
    assert result.completed and result.desired_met and result.adequate_met and result.time_s == 20.0
    assert result.error_area_m2 == 0.0 and result.rating == 2


def test_acquisition_counts_from_the_start_of_the_dwell() -> None:
    path = [(0.1 * i, 0.5 - 0.05 * i, -0.2 + 0.02 * i) for i in range(11)]  # reaches the centre at 1.0 s
    path += [(1.0 + 0.1 * i, 0.0, 0.0) for i in range(1, 8)]
    result = score_acquisition(BULLSEYE, path, reversals=0)
    entered = min(t for t, u, v in path if max(abs(u), abs(v)) <= BULLSEYE.desired_m)
    assert result.completed and result.time_s == pytest.approx(entered) and result.desired_met


def test_the_cooper_harper_tree() -> None:
    assert cooper_harper(controllable=False, adequate=False, desired=False, busy=False) == 10
    assert cooper_harper(controllable=True, adequate=False, desired=False, busy=True) == 8
    assert cooper_harper(controllable=True, adequate=True, desired=False, busy=False) == 4
    assert cooper_harper(controllable=True, adequate=True, desired=True, busy=True) == 3


def test_an_operator_finds_the_band_in_the_picture_and_steers_towards_it() -> None:
    picture = tracking_picture(TRACK, 0.004)
    h = picture.shape[0]
    blue = find_blue(picture)
    assert blue[h // 2 + round(TRACK.levels[0] / 0.004), 60] and not blue[10, 10]
    centre_on_first = picture[h // 2 - 90 : h // 2 + 90, 0:192]  # the first stretch at the view's centre
    below = np.roll(centre_on_first, 30, axis=0)  # the band lower in the view: pitch down
    operator = Operator(OperatorModel("crossover"), focal_px=300.0, rng=np.random.default_rng(0))
    operator.seen_delay_s = 0.0
    yaw, pitch = operator.look(below, 0.0)
    assert yaw > 0 and pitch < 0
    assert find_blue(acquisition_picture(BULLSEYE, 0.002)).any()


def test_the_protocol_runs_each_case_once_in_a_participants_own_order() -> None:
    protocol = load_protocol(None)
    assert [m.name for m in protocol.models()] == ["crossover", "high-gain", "low-gain", "move-and-wait"]
    runs = protocol.conditions("B")
    assert len(runs) == 18 and sum(r.task == "tracking" for r in runs) == 6
    cases = {(r.delay_s, r.prediction, r.start) for r in runs if r.task == "acquisition"}
    assert len(cases) == 12
    assert [(r.delay_s, r.prediction) for r in runs] != [
        (r.delay_s, r.prediction) for r in protocol.conditions("C")
    ]


@pytest.mark.parametrize("n", [2, 3, 5, 6])
def test_the_orders_are_a_williams_design_each_case_following_each_other_equally_often(n: int) -> None:
    rows = [williams_row(n, r) for r in range(williams_rows(n))]
    assert all(sorted(row) == list(range(n)) for row in rows)
    assert all(sorted(col) == sorted(list(range(n)) * (len(rows) // n)) for col in zip(*rows, strict=True))
    pairs = Counter(pair for row in rows for pair in itertools.pairwise(row))
    assert len(pairs) == n * (n - 1) and len(set(pairs.values())) == 1, pairs


def test_six_participants_given_rows_in_turn_fly_the_cases_balanced() -> None:
    protocol = load_protocol(None)
    firsts = {(c.delay_s, c.prediction) for k in range(6) for c in protocol.conditions(f"P{k}", order=k)[:1]}
    assert len(firsts) == 6  # each case first once
    assert protocol.conditions("B", order=7) == protocol.conditions("B", order=1)


def test_the_results_file_is_replaced_whole_and_a_bad_line_is_named(tmp_path: Path) -> None:
    results = tmp_path / "r.jsonl"
    run = {"operator": "x", "task": "tracking", "delay_s": 0.5, "prediction": True, "start": ""}
    write_results(results, [run, run])
    assert read_results(results) == [run, run] and not list(tmp_path.glob(".*.tmp"))
    results.write_text(json.dumps(run) + '\n{"operator": \n')
    with pytest.raises(ResultsError, match=r"r.jsonl:2: not a study run"):
        read_results(results)


def test_the_simulated_scene_shows_the_task_where_the_gimbal_points(tmp_path: Path) -> None:
    """``onboard.sim_task``: the line on the plane ahead, its band at the red dot from the task's start."""
    from teleview.common.rig import load_rig  # noqa: PLC0415
    from teleview.sim.render import render_ptz  # noqa: PLC0415
    from teleview.sim.scenes import task_world  # noqa: PLC0415

    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text("onboard:\n  sim_task: {task: tracking, distance_m: 3.0}\n")
    rig = load_rig(rig_file)
    assert rig.onboard.sim_task is not None and rig.onboard.sim_task.task == "tracking"
    world = task_world("tracking", distance_m=3.0)
    yaw, pitch = attitude_towards(TRACK.start(), 3.0)
    q = quat_from_euler(math.radians(yaw), math.radians(pitch))
    image = render_ptz(world, rig.ptz.model(), q, 5.0, size=(320, 180))
    blue = find_blue(image)
    assert blue[85:95, 165:175].any() and not blue[:40].any()


def _flown(case: SessionCase, rating: int, who: str = "B") -> dict[str, object]:
    return {"operator": who, "rating": rating, **case.fields(), "task": case.condition.task}


def test_a_session_calibrates_the_rater_then_flies_the_protocol_and_goes_on_where_it_stopped() -> None:
    protocol = load_protocol(None)
    cal, records = protocol.calibration, list[dict[str, object]]()
    seen = []
    # Round 1: the five examples, then the checks rated two units off one baseline: not proficient.
    for _ in range(len(cal.examples) + len(cal.checks)):
        case = next_case(protocol, "B", records)
        assert case is not None
        assert not re.search(r"\d\.\d|predict|delay", case.label()), case.label()
        off = 2 if case.phase == "check" and case.number == 1 else 0
        records.append(_flown(case, (case.baseline or 5) + off))
        seen.append((case.phase, case.round))
    assert seen == [("example", 1)] * 5 + [("check", 1)] * 3
    assert calibration_outcome(protocol, records, "B") == "round 1 not proficient: more examples"
    # Round 2: the three more examples, the checks again, each within one unit: proficient.
    for _ in range(len(cal.more_examples) + len(cal.checks)):
        case = next_case(protocol, "B", records)
        assert case is not None and case.round == 2
        records.append(_flown(case, (case.baseline or 5) + (1 if case.phase == "check" else 0)))
    assert calibration_outcome(protocol, records, "B") == "proficient in round 2"
    runs = protocol.conditions("B")
    for k, want in enumerate(runs):
        case = next_case(protocol, "B", [*records, {"operator": "someone else", "phase": "run"}])
        assert case is not None and case.phase == "run" and case.label() == f"run {k + 1} of 18: {want.task}"
        assert case.condition == want and case.baseline is None
        records.append(_flown(case, 3))
    assert next_case(protocol, "B", records) is None


def test_a_rater_proficient_at_once_goes_straight_to_the_runs() -> None:
    protocol, records = load_protocol(None), list[dict[str, object]]()
    for _ in range(8):
        case = next_case(protocol, "C", records)
        assert case is not None
        records.append(_flown(case, case.baseline or 0, "C"))
    case = next_case(protocol, "C", records)
    assert case is not None and case.phase == "run" and case.number == 1
