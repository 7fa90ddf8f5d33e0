"""``teleview onboard`` options override the rig YAML: frame rates and link adaptation."""

from __future__ import annotations

from teleview.common.cli import build_parser
from teleview.common.devices import SimCamera
from teleview.onboard.commands import _rig_for


def test_link_adaptation_follows_the_flag_or_the_config() -> None:
    parse = build_parser().parse_args
    assert _rig_for(parse(["onboard"])).onboard.adapt_to_link is True  # the config's default
    assert _rig_for(parse(["onboard", "--no-adapt-to-link"])).onboard.adapt_to_link is False
    rig = _rig_for(parse(["onboard", "--ptz-fps", "12"]))
    assert isinstance(rig.onboard.ptz, SimCamera) and rig.onboard.ptz.fps == 12
