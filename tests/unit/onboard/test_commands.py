from __future__ import annotations

import pytest

from teleview.common import messages
from teleview.common.rig import RigConfig
from teleview.onboard.command_gate import CommandRejected, check_command

RIG = RigConfig()


def cmd(**kw: object) -> messages.GimbalCommand:
    return messages.GimbalCommand(sent_ns=0, **kw)  # type: ignore[arg-type]


def test_commands_within_the_limits_pass() -> None:
    for c in (cmd(yaw=120.0, pitch=-120.0), cmd(mode="angle", yaw=-170.0, pitch=-90.0), cmd(zoom_mm=50.0)):
        check_command(c, RIG.onboard, RIG)


@pytest.mark.parametrize(
    "c",
    [
        cmd(yaw=121.0),
        cmd(pitch=-200.0),
        cmd(mode="angle", pitch=31.0),
        cmd(mode="angle", yaw=181.0),
        cmd(zoom_mm=4.0),
        cmd(zoom_mm=51.0),
    ],
)
def test_commands_beyond_the_limits_are_refused(c: messages.GimbalCommand) -> None:
    with pytest.raises(CommandRejected) as info:
        check_command(c, RIG.onboard, RIG)
    assert info.value.reason == "out_of_range"


def test_non_finite_values_are_refused() -> None:
    with pytest.raises(CommandRejected) as info:
        check_command(cmd(yaw=float("nan")), RIG.onboard, RIG)
    assert info.value.reason == "not_finite"
