"""Sizes a reader can hold in their head: no shipped module over :data:`MAX_MODULE_LINES` lines, no
function over :data:`MAX_FUNCTION_LINES` (ruff holds branches and statements; this holds length)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60


def shipped() -> list[Path]:
    return sorted(ROOT.glob("*/src/teleview/**/*.py"))


def long_functions(path: Path) -> list[tuple[str, int]]:
    """(qualified name, lines) of each function in ``path`` longer than the limit."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = prefix
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}."
                if not isinstance(child, ast.ClassDef):
                    lines = (child.end_lineno or child.lineno) - child.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        found.append((name[:-1], lines))
            visit(child, name)

    visit(tree, "")
    return found


def test_no_module_is_over_the_limit() -> None:
    files = shipped()
    assert len(files) > 50
    over = {
        str(p.relative_to(ROOT)): n
        for p in files
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not over, over


def test_no_function_is_over_the_limit() -> None:
    over = {f"{p.relative_to(ROOT)}:{name}": n for p in shipped() for name, n in long_functions(p)}
    assert not over, over


def test_the_length_check_sees_nested_functions(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    body = "\n".join(f"        x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    module.write_text(f"class C:\n    def f(self):\n{body}\n")
    assert long_functions(module) == [("C.f", MAX_FUNCTION_LINES + 1)]
