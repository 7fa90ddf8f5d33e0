"""Where code may reach. ``common`` and ``sim`` import no other portion of ours. The display station
(``ground``) imports neither the drone's code nor the servo cell, the calibration or the study, and the
operator's page imports nothing of the ground (it relays what the ground publishes). The servo cell is a
system of its own. Calibration and the study build on the display station's compositor, history and
ingest, and calibration on the cell's stereo model: the interfaces ARCHITECTURE.md names. The study's mode
on the page is an observer the operator defines (``teleview.operator.observer``): the study imports the
operator, never the other way. The
deployment tools (``deploy``) build on ``common`` only. Nothing imports the demo, which starts
everything. The harness (real processes, probes, the browser) is for the tests and the benchmarks only:
no service imports it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = (
    "common",
    "sim",
    "onboard",
    "ground",
    "cell",
    "calibrate",
    "study",
    "deploy",
    "operator",
    "demo",
    "harness",
)
#: portion -> the portions it may import (besides itself)
ALLOWED = {
    "common": (),
    "sim": ("common",),
    "onboard": ("common", "sim"),
    "ground": ("common", "sim"),
    "cell": ("common", "sim"),
    "calibrate": ("common", "sim", "ground", "cell"),
    "study": ("common", "sim", "ground", "operator"),
    "deploy": ("common",),
    "operator": ("common",),
    "demo": ("common", "sim", "onboard", "ground", "cell", "calibrate", "study", "operator"),
    "harness": ("common",),
}
HARNESS = "teleview.harness"
#: Shipped modules besides the benchmarks (``bench_*.py``) that may use the harness, and why.
HARNESS_USERS = {
    "study/src/teleview/study/live.py": "study simulate --live starts the services as a benchmark does",
    "deploy/src/teleview/deploy/namespaces.py": "the tests' second host, in a network namespace",
}
FORBIDDEN = {
    portion: tuple(f"teleview.{other}" for other in OURS if other != portion and other not in allowed)
    for portion, allowed in ALLOWED.items()
}


def test_every_portion_has_its_rule() -> None:
    on_disk = {p.parent.parent.name for p in ROOT.glob("*/src/teleview")}
    assert on_disk == set(OURS) == set(ALLOWED), on_disk ^ set(ALLOWED)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return found


@pytest.mark.parametrize("portion", sorted(FORBIDDEN))
def test_a_portion_imports_only_what_it_may(portion: str) -> None:
    files = sorted((ROOT / portion / "src").rglob("*.py"))
    assert files, f"no modules under {portion}/src"
    wrong = [
        f"{path.relative_to(ROOT)}:{line}: {module}"
        for path in files
        for line, module in imported_modules(path)
        if any(module == f or module.startswith(f + ".") for f in FORBIDDEN[portion])
        and not (module.startswith(HARNESS) and may_use_harness(path))
    ]
    assert not wrong, "\n".join(wrong)


def may_use_harness(path: Path) -> bool:
    return path.name.startswith("bench_") or str(path.relative_to(ROOT)) in HARNESS_USERS


def test_only_the_tests_and_the_benchmarks_use_the_harness() -> None:
    users = sorted(
        str(path.relative_to(ROOT))
        for portion in OURS
        if portion != "harness"
        for path in (ROOT / portion / "src").rglob("*.py")
        if any(module.startswith(HARNESS) for _, module in imported_modules(path))
    )
    assert users, "nothing uses the harness: the check would pass whatever it saw"
    wrong = [user for user in users if not may_use_harness(ROOT / user)]
    assert not wrong, f"services that import the test harness: {wrong}"
    assert set(HARNESS_USERS) <= set(users), "a listed user no longer needs the harness: take it off"


def test_the_check_sees_an_import_where_there_is_one(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from teleview.onboard.camera import sim\n")
    assert imported_modules(module) == [(2, "teleview.onboard.camera")]


#: The most of the shipped source lines one portion may hold: past it, the portion hides a system.
LARGEST_SHARE = 0.35


def test_no_portion_holds_more_than_its_share_of_the_source() -> None:
    lines = {
        portion: sum(len(p.read_text().splitlines()) for p in (ROOT / portion / "src").rglob("*.py"))
        for portion in OURS
    }
    total = sum(lines.values())
    shares = {portion: round(n / total, 3) for portion, n in lines.items()}
    assert all(n > 0 for n in lines.values()), lines
    assert max(shares.values()) <= LARGEST_SHARE, sorted(shares.items(), key=lambda kv: -kv[1])
