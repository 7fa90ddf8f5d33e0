"""ARCHITECTURE.md stays true: every file it cites exists, every class, method and function it names is
defined in the code, and each hop of a frame's path names a function that calls the next hop's, hands off
to it (the hand-off it names is put in by one and taken from by the other), or publishes to it (the next is
a Zenoh subscriber's callback)."""

from __future__ import annotations

import ast
import itertools
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "ARCHITECTURE.md"
#: A cited file: a relative path with a folder and an extension (key expressions have braces, so none).
PATH = re.compile(r"`([\w.-]+(?:/[\w.-]+)+\.(?:py|md|html|yaml|toml))`")
#: A cited name: ``Class.method``, ``Class`` or ``function`` in backticks.
NAME = re.compile(r"`([A-Z]\w*(?:\.\w+)?|_?[a-z]\w*_\w+)`")


@cache
def definitions() -> dict[str, set[str]]:
    """Every class (with its methods) and module-level function of the shipped code, and every attribute
    a method sets on ``self`` (a hand-off the page names): name -> members."""
    found: dict[str, set[str]] = {}
    for path in ROOT.glob("*/src/teleview/**/*.py"):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef):
                methods = {n.name for n in node.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
                found.setdefault(node.name, set()).update(methods)
                for n in ast.walk(node):
                    target = n.target if isinstance(n, ast.AnnAssign) else None
                    targets = n.targets if isinstance(n, ast.Assign) else [target] if target else []
                    for t in targets:
                        if (
                            isinstance(t, ast.Attribute)
                            and isinstance(t.value, ast.Name)
                            and t.value.id == "self"
                        ):
                            found.setdefault(t.attr, set())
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


HOP = re.compile(r"^\d+\. \*\*[^*]+\*\* `([\w/.-]+\.py):(\w+)\.(\w+)`(.*)$", re.M)
THROUGH = re.compile(r"hands off through `(\w+)`")
ZENOH = re.compile(r"puts .* on `teleview/")
TAKES = {"take", "take_due", "take_first", "peek", "snapshot", "picture"}


@dataclass(frozen=True)
class Hop:
    path: str
    owner: str
    name: str
    then: str  # how it reaches the next: "calls", "zenoh" or the hand-off's attribute


def hops(text: str) -> list[Hop]:
    section = text.split("## One frame, from capture to the browser", 1)[1].split("\n## ", 1)[0]
    found = []
    for path, owner, name, rest in HOP.findall(section):
        through = THROUGH.search(rest)
        then = through.group(1) if through else "zenoh" if ZENOH.search(rest) else "calls"
        found.append(Hop(path, owner, name, then))
    return found


def method(hop: Hop) -> ast.FunctionDef:
    """The hop's function, found in its file (AssertionError naming it if it is not there)."""
    tree = ast.parse((ROOT / hop.path).read_text())
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name == hop.owner:
            for item in node.body:
                if isinstance(item, ast.FunctionDef) and item.name == hop.name:
                    return item
    raise AssertionError(f"{hop.path} has no {hop.owner}.{hop.name}")


def reach(hop: Hop) -> list[ast.AST]:
    """The hop's function and the methods of its class it calls on ``self`` (one level down)."""
    tree = ast.parse((ROOT / hop.path).read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == hop.owner)
    methods = {n.name: n for n in cls.body if isinstance(n, ast.FunctionDef)}
    body = method(hop)
    called = {
        n.func.attr
        for n in ast.walk(body)
        if isinstance(n, ast.Call)
        and isinstance(n.func, ast.Attribute)
        and isinstance(n.func.value, ast.Name)
        and n.func.value.id == "self"
    }
    return [body, *(methods[name] for name in sorted(called & set(methods)))]


def called_names(nodes: list[ast.AST]) -> set[str]:
    return {
        n.func.attr if isinstance(n.func, ast.Attribute) else n.func.id
        for node in nodes
        for n in ast.walk(node)
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute | ast.Name)
    }


def used_names(nodes: list[ast.AST]) -> set[str]:
    return {
        n.attr if isinstance(n, ast.Attribute) else n.id
        for node in nodes
        for n in ast.walk(node)
        if isinstance(n, ast.Attribute | ast.Name)
    }


@cache
def subscribed() -> set[str]:
    """Every name handed to a ``declare_subscriber`` call in the shipped code (the callbacks)."""
    names: set[str] = set()
    for path in ROOT.glob("*/src/teleview/**/*.py"):
        for n in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(n, ast.Call)
                and isinstance(n.func, ast.Attribute)
                and n.func.attr == "declare_subscriber"
            ):
                names |= used_names(list(n.args[1:]))
    return names


def broken_links(path: list[Hop]) -> list[str]:
    """Each hop that neither calls the next, hands off to it, nor publishes to it."""
    broken = []
    for hop, after in itertools.pairwise(path):
        here, there = reach(hop), reach(after)
        if hop.then == "calls":
            ok = after.name in called_names(here)
        elif hop.then == "zenoh":
            ok = "put" in called_names(here) and after.name in subscribed()
        else:
            ok = (
                hop.then in used_names(here)
                and hop.then in used_names(there)
                and bool(TAKES & called_names(there))
            )
        if not ok:
            broken.append(f"{hop.owner}.{hop.name} -/-> {after.owner}.{after.name} ({hop.then})")
    return broken


def test_each_hop_of_a_frame_reaches_the_next_in_the_code() -> None:
    path = hops(DOC.read_text())
    assert len(path) >= 6, path
    assert not broken_links(path), broken_links(path)


def test_the_hop_check_sees_a_link_that_is_not_there() -> None:
    path = hops(DOC.read_text())
    by_name = {hop.name: hop for hop in path}
    encode, decode = by_name["encode_loop"], by_name["loop"]
    assert broken_links([Hop(encode.path, encode.owner, encode.name, "calls"), decode])
    assert broken_links([Hop(decode.path, decode.owner, decode.name, "_to_encoder"), encode])
    with pytest.raises(AssertionError, match=r"no Display\.no_such_hop"):
        method(Hop(encode.path, "Display", "no_such_hop", "calls"))


def test_the_checks_notice_a_name_that_is_gone() -> None:
    assert cited_names("`Display.render_loop` and `Display.no_such_method`") == [
        "Display.render_loop",
        "Display.no_such_method",
    ]
    assert "no_such_method" not in definitions()["Display"]
