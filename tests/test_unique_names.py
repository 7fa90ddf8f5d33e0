"""Every class name in the shipped code is unique, so a name says which class it is without its
module (``ServoConfig`` is the config section, ``LoopSettings`` the servo loop's)."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def class_names(paths: list[Path]) -> dict[str, list[str]]:
    where: dict[str, list[str]] = defaultdict(list)
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ClassDef):
                where[node.name].append(
                    f"{path.relative_to(path.parents[len(path.parents) - 2])}:{node.lineno}"
                )
    return where


def test_every_class_name_is_defined_once() -> None:
    paths = sorted(ROOT.glob("*/src/teleview/**/*.py"))
    assert len(paths) > 100, "the modules were not found"
    clashes = {name: places for name, places in class_names(paths).items() if len(places) > 1}
    assert not clashes, clashes


def test_the_check_sees_a_clash(tmp_path: Path) -> None:
    for name in ("a.py", "b.py"):
        (tmp_path / name).write_text("class View:\n    pass\n")
    assert len(class_names(sorted(tmp_path.glob("*.py")))["View"]) == 2
