"""Two hand-offs between threads in the whole system: ``Latest`` and ``InOrder``
(``common/src/teleview/common/handoff.py``). No other shipped class holds a condition or a queue of the
standard library's, and every deque is named here with what it is: a window of figures or private state,
never a way to pass items from one thread to another. (The harness, which only tests and benchmarks
use, is not the system's and keeps conditions of its own to wait for a process's lines.)"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HANDOFFS = "common/src/teleview/common/handoff.py"
WAITS = {"Condition", "Queue", "SimpleQueue", "LifoQueue", "PriorityQueue"}
LIBRARIES = {"threading", "queue", "asyncio", "multiprocessing"}
#: file -> the attributes (or fields) that hold a deque, and what each is.
DEQUES = {
    "cell/src/teleview/cell/robot/sim.py": {"_queue": "the simulated arm's command delay, on its own thread"},
    "cell/src/teleview/cell/simulate.py": {"line": "the offline servo loop's dead time, one thread"},
    "cell/src/teleview/cell/control.py": {
        "_delayed": "the Smith predictor's model delay, the control thread's",
        "_times": "the predictor's recent outputs, the control thread's",
        "_past": "the predictor's recent outputs, the control thread's",
    },
    "common/src/teleview/common/clock.py": {"_window": "the clock offset estimator's exchanges (locked)"},
    "common/src/teleview/common/netem.py": {"log": "Toxiproxy's last lines, for an error message"},
    "ground/src/teleview/ground/ingest.py": {"_recent_order": "attitude samples seen, to drop repeats"},
    "ground/src/teleview/ground/stages.py": {"_items": "a window of each stream's stage times (locked)"},
    "operator/src/teleview/operator/video_relay.py": {
        "units": "each camera's access units on their way to one page, the event loop's",
        "texts": "the page/* messages on their way to one page, the event loop's",
    },
    "ground/src/teleview/ground/link_report.py": {
        "_arrivals": "a second of arrivals, for the report (locked)"
    },
    "ground/src/teleview/ground/display.py": {
        "latencies_ms": "figures the benchmarks read",
        "compose_ms": "figures the benchmarks read",
    },
    "onboard/src/teleview/onboard/service.py": {"_attitude_times": "the attitude rate, for the health"},
    "onboard/src/teleview/onboard/gimbal/mavlink_link.py": {"_offsets": "a boot clock's offset window"},
    "onboard/src/teleview/onboard/link_adapt.py": {"_ages": "the attitude's ages, for the link adapter"},
    "onboard/src/teleview/onboard/camera/stream.py": {
        "_encode_ms": "encode times, for the health",
        "_published_at": "publication times, for the rate",
    },
    "operator/src/teleview/operator/page_limits.py": {"_taken": "a page's input times, for its rate limit"},
    "study/src/teleview/study/simulate.py": {"frames": "the simulated display's delay, one thread"},
}


def shipped() -> list[Path]:
    return sorted(p for p in ROOT.glob("*/src/teleview/**/*.py") if not p.is_relative_to(ROOT / "harness"))


def called(node: ast.Call) -> str | None:
    func = node.func
    return func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None


def deque_holders(tree: ast.AST) -> set[str]:
    """The names assigned a ``deque(...)``: ``self.x = deque()``, ``x: deque[...] = deque()``, and fields
    whose type holds one (``x: dict[str, deque[bytes]] = field(...)``)."""
    held = set()
    for node in ast.walk(tree):
        typed = isinstance(node, ast.AnnAssign) and "deque" in ast.unparse(node.annotation)
        if typed or (isinstance(node, ast.Assign | ast.AnnAssign) and isinstance(node.value, ast.Call)):
            if not typed and called(node.value) != "deque":  # type: ignore[arg-type]
                continue
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                held.add(t.attr if isinstance(t, ast.Attribute) else t.id if isinstance(t, ast.Name) else "?")
    return held


def waits_in(tree: ast.AST) -> list[tuple[int, str]]:
    """Where the standard library's conditions and queues are made or imported by name."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in WAITS:
            if isinstance(node.func.value, ast.Name) and node.func.value.id in LIBRARIES:
                found.append((node.lineno, f"{node.func.value.id}.{node.func.attr}"))
        elif isinstance(node, ast.ImportFrom) and node.module in LIBRARIES:
            found += [(node.lineno, f"{node.module}.{a.name}") for a in node.names if a.name in WAITS]
    return found


def test_only_the_two_handoffs_wait_on_a_condition_or_queue() -> None:
    waits = {
        f"{path.relative_to(ROOT)}:{line}: {what}"
        for path in shipped()
        for line, what in waits_in(ast.parse(path.read_text()))
    }
    assert waits, "no condition found at all: the check would pass whatever it saw"
    outside = sorted(w for w in waits if not w.startswith(HANDOFFS))
    assert not outside, outside
    classes = [n.name for n in ast.parse((ROOT / HANDOFFS).read_text()).body if isinstance(n, ast.ClassDef)]
    waiting = [c for c in classes if c in ("Latest", "InOrder")]
    assert waiting == ["Latest", "InOrder"], classes


def test_every_deque_is_a_window_or_private_state_named_here() -> None:
    found = {
        str(path.relative_to(ROOT)): holders
        for path in shipped()
        if (holders := deque_holders(ast.parse(path.read_text())))
    }
    found.pop(HANDOFFS, None)
    unnamed = {f: sorted(h - set(DEQUES.get(f, {}))) for f, h in found.items() if h - set(DEQUES.get(f, {}))}
    assert not unnamed, f"a deque not named in DEQUES (a hand-off should be Latest or InOrder): {unnamed}"
    gone = {
        f: sorted(set(d) - found.get(f, set())) for f, d in DEQUES.items() if set(d) - found.get(f, set())
    }
    assert not gone, f"named here but no longer in the code: {gone}"


def test_the_checks_see_a_condition_and_a_deque(tmp_path: Path) -> None:
    tree = ast.parse(
        "import threading\nclass A:\n    def __init__(self):\n        self.c = threading.Condition()\n"
        "        self.q: deque[int] = deque()\n"
    )
    assert waits_in(tree) == [(4, "threading.Condition")]
    assert waits_in(ast.parse("from queue import SimpleQueue\nCondition('a study condition')\n")) == [
        (1, "queue.SimpleQueue")
    ]
    assert deque_holders(tree) == {"q"}
