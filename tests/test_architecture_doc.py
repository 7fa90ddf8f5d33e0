"""ARCHITECTURE.md stays true: every file it cites exists, every class, method and function it names is
defined in the code, and a frame reaches the browser in at most six hops."""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "ARCHITECTURE.md"
#: A cited file: a relative path with a folder and an extension (key expressions have braces, so none).
PATH = re.compile(r"`([\w.-]+(?:/[\w.-]+)+\.(?:py|md|html|yaml|toml))`")
#: A cited name: ``Class.method``, ``Class`` or ``function`` in backticks.
NAME = re.compile(r"`([A-Z]\w*(?:\.\w+)?|_?[a-z]\w*_\w+)`")


@cache
def definitions() -> dict[str, set[str]]:
    """Every class (with its methods) and module-level function of the shipped code: name -> members."""
    found: dict[str, set[str]] = {}
    for path in ROOT.glob("*/src/teleview/**/*.py"):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef):
                methods = {n.name for n in node.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
                found.setdefault(node.name, set()).update(methods)
            elif isinstance(node, ast.FunctionDef):
                found.setdefault(node.name, set())
    return found


def cited_names(text: str) -> list[str]:
    return [n for n in NAME.findall(text) if not n.isupper()]  # FLAGS and KEYS aside


def test_every_cited_file_exists() -> None:
    paths = PATH.findall(DOC.read_text())
    assert len(paths) > 15
    missing = [p for p in paths if not (ROOT / p).exists()]
    assert not missing, missing


def test_every_cited_class_method_and_function_is_defined() -> None:
    names = cited_names(DOC.read_text())
    assert len(names) > 15
    defined = definitions()
    missing = []
    for name in names:
        owner, _, member = name.partition(".")
        if owner not in defined or (member and member not in defined[owner]):
            missing.append(name)
    assert not missing, missing


def test_a_frame_reaches_the_browser_in_at_most_six_hops() -> None:
    text = DOC.read_text()
    section = text.split("## One frame, from capture to the browser", 1)[1].split("\n## ", 1)[0]
    hops = re.findall(r"^\d+\. ", section, re.M)
    assert 1 < len(hops) <= 6, hops


def test_the_checks_notice_a_name_that_is_gone() -> None:
    assert cited_names("`Display.render_loop` and `Display.no_such_method`") == [
        "Display.render_loop",
        "Display.no_such_method",
    ]
    assert "no_such_method" not in definitions()["Display"]
