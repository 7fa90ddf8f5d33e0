"""The package layout of design §3: PEP 420 portions, no ``teleview/__init__.py`` anywhere."""

from __future__ import annotations

import operator
from pathlib import Path

import teleview

ROOT = Path(__file__).resolve().parents[1]
PORTIONS = ("common", "sim", "onboard", "ground", "cell", "calibrate", "study", "deploy", "operator", "demo")


def test_no_portion_has_a_teleview_init() -> None:
    found = sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("*/src/teleview/__init__.py"))
    assert found == [], f"teleview is a namespace package; remove {found}"


def test_every_portion_is_on_the_namespace_path() -> None:
    paths = {Path(p).resolve() for p in teleview.__path__}
    for portion in PORTIONS:
        assert (ROOT / portion / "src" / "teleview").resolve() in paths, portion
        assert (ROOT / portion / "src" / "teleview" / portion / "py.typed").is_file(), portion


def test_operator_portion_does_not_shadow_the_standard_library() -> None:
    assert hasattr(operator, "itemgetter")
