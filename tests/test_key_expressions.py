"""Every Zenoh key expression the code uses comes from ``teleview.common.keys``: no string that starts
with ``teleview/`` anywhere else in the shipped code (docstrings, which name keys for the reader, aside)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KEYS = ROOT / "common" / "src" / "teleview" / "common" / "keys.py"


def docstrings(tree: ast.AST) -> set[int]:
    """The ids of the string constants that are docstrings."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                found.add(id(first.value))
    return found


def typed_keys(path: Path) -> list[tuple[int, str]]:
    """(line, text) of each string constant, or f-string part, in ``path`` that starts a key expression."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = docstrings(tree)
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and node.value.startswith("teleview/")
        and id(node) not in skip
    ]


def test_no_key_expression_is_typed_outside_keys() -> None:
    files = [p for p in sorted(ROOT.glob("*/src/teleview/**/*.py")) if p != KEYS]
    assert len(files) > 50
    found = [f"{p.relative_to(ROOT)}:{line}: {text!r}" for p in files for line, text in typed_keys(p)]
    assert not found, "use teleview.common.keys:\n" + "\n".join(found)


def test_the_check_finds_a_typed_key_in_an_f_string_and_not_in_a_docstring(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text('"""teleview/{v}/doc"""\ndef f(v):\n    return f"teleview/{v}/view/composite"\n')
    assert typed_keys(module) == [(3, "teleview/")]
