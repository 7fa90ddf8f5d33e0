"""Where code may reach: ``ground`` never imports ``onboard`` (the simulator both use is ``teleview.sim``),
``sim`` and ``common`` import neither, so each side ships and runs without the other's code."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: portion -> the portions it must not import
FORBIDDEN = {
    "ground": ("teleview.onboard", "teleview.demo"),
    "sim": ("teleview.onboard", "teleview.ground", "teleview.operator", "teleview.demo"),
    "common": ("teleview.onboard", "teleview.ground", "teleview.operator", "teleview.sim", "teleview.demo"),
    # The demo starts every component; no component starts the demo.
    "onboard": ("teleview.demo",),
    "operator": ("teleview.demo",),
}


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
    ]
    assert not wrong, "\n".join(wrong)


def test_the_check_sees_an_import_where_there_is_one(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from teleview.onboard.camera import sim\n")
    assert imported_modules(module) == [(2, "teleview.onboard.camera")]
