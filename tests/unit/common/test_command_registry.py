"""``teleview`` finds its subcommands through the ``teleview.commands`` entry points each portion names,
not through a list in ``common``."""

from __future__ import annotations

import argparse
from importlib.metadata import entry_points
from pathlib import Path

from teleview.common import cli


def subcommands(parser: argparse.ArgumentParser) -> set[str]:
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return set(actions[0].choices)


def test_every_portion_registers_through_an_entry_point() -> None:
    registered = {ep.value.split(":")[0] for ep in entry_points(group=cli.COMMANDS_GROUP)}
    assert {
        "teleview.onboard.commands",
        "teleview.ground.commands",
        "teleview.operator.commands",
        "teleview.cell.commands",
        "teleview.common.commands",
    } <= registered
    names = subcommands(cli.build_parser())
    assert {"onboard", "ground", "operator", "demo", "servo", "stereo", "eval", "bench", "netem"} <= names


def test_common_names_no_portion_of_its_own_accord() -> None:
    source = Path(cli.__file__).read_text(encoding="utf-8")
    assert "teleview.onboard" not in source and "teleview.ground" not in source
