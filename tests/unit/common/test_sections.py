"""Each service's section of ``--config``: the file sets what the flags leave out, a flag overrides the
file, ``--id`` names the vehicle or the cell, and a bad key or flag is named (the command's own parser,
as a user runs it)."""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from teleview.common.cell_devices import SimRobotConfig, UrRobotConfig, V4l2StereoConfig
from teleview.common.cli import build_parser
from teleview.common.config import ConfigError, UsageError, convert
from teleview.common.rig import RigConfig, load_rig, rig_for_command
from teleview.common.sections import DISPLAY_MODES, GroundConfig
from teleview.ground.compositor import MODES
from teleview.ground.service import GroundService

PARSER = build_parser()


def rig(tmp_path: Path, text: str, *argv: str, section: str | None) -> RigConfig:
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    return rig_for_command(PARSER.parse_args([*argv, "--config", str(path)]), section)


def test_the_ground_takes_its_section_and_its_flags_override_it(tmp_path: Path) -> None:
    text = "ground:\n  rate: 30\n  size: [640, 360]\n  mode: delayed\n  feed_forward: false\n  delay: 0.5\n"
    from_file = rig(tmp_path, text, "ground", section="ground").ground
    assert (from_file.rate, from_file.size, from_file.mode, from_file.delay) == (
        30,
        (640, 360),
        "delayed",
        0.5,
    )
    assert not from_file.feed_forward and from_file.attitude_trigger
    flags = rig(
        tmp_path, text, "ground", "--rate", "45", "--feed-forward", "--no-attitude-trigger", section="ground"
    ).ground
    assert (flags.rate, flags.size, flags.feed_forward, flags.attitude_trigger) == (
        45,
        (640, 360),
        True,
        False,
    )
    assert rig(tmp_path, "", "ground", section="ground").ground == RigConfig().ground  # no section: defaults


def test_the_operator_takes_its_section(tmp_path: Path) -> None:
    text = "operator:\n  http: 127.0.0.1:9000\n  full_stick_deg_s: 30\n"
    operator = rig(tmp_path, text, "operator", section="operator").operator
    assert (operator.http, operator.full_stick_deg_s) == ("127.0.0.1:9000", 30)
    assert rig(
        tmp_path, text, "operator", "--http", "127.0.0.1:9001", section="operator"
    ).operator.http.endswith(":9001")


def test_the_servo_takes_its_section_with_a_tagged_robot(tmp_path: Path) -> None:
    text = "servo:\n  cell: c2\n  robot: {type: ur, host: 10.0.0.2}\n  lam: 1.5\n"
    text += "  goal: [0.3, 0.1, 0.4, 0, 0, 5]\n"
    servo = rig(tmp_path, text, "servo", section="servo").servo
    assert servo.cell == "c2" and servo.robot == UrRobotConfig(host="10.0.0.2") and servo.lam == 1.5
    assert servo.goal == (0.3, 0.1, 0.4, 0, 0, 5) and servo.dead_time == "auto"
    flags = rig(
        tmp_path,
        text,
        "servo",
        "--lam",
        "3",
        "--robot",
        "sim",
        "--id",
        "c9",
        "--dead-time",
        "2",
        section="servo",
    ).servo
    assert (flags.lam, flags.robot, flags.cell, flags.dead_time) == (3, SimRobotConfig(), "c9", 2)


def test_the_stereo_source_takes_its_section_with_a_tagged_camera(tmp_path: Path) -> None:
    text = "stereo_source:\n  camera: {type: v4l2, left: /dev/video2, fps: 5}\n  vision_delay: 1.5\n"
    source = rig(tmp_path, text, "stereo", "source", section="stereo_source").stereo_source
    assert source.camera == V4l2StereoConfig(left="/dev/video2", fps=5) and source.vision_delay == 1.5
    flags = rig(
        tmp_path, text, "stereo", "source", "--vision-delay", "0", "--camera", "sim", section="stereo_source"
    )
    assert flags.stereo_source.vision_delay == 0 and flags.stereo_source.camera.__struct_config__.tag == "sim"


def test_id_names_the_vehicle_of_a_vehicles_service(tmp_path: Path) -> None:
    assert rig(tmp_path, "vehicle: uav7\n", "onboard", section=None).vehicle == "uav7"
    assert rig(tmp_path, "vehicle: uav7\n", "ground", "--id", "uav8", section="ground").vehicle == "uav8"
    with pytest.raises(UsageError, match=r"--id: id 'a/b' must be"):
        rig(tmp_path, "", "ground", "--id", "a/b", section="ground")


@pytest.mark.parametrize(
    ("text", "argv", "section", "error", "message"),
    [
        (
            "ground:\n  rate: -1\n",
            ("ground",),
            "ground",
            ConfigError,
            "rig.yaml: ground.rate: Expected `float` >= 1",
        ),
        (
            "ground:\n  frame_rate: 30\n",
            ("ground",),
            "ground",
            ConfigError,
            "rig.yaml: ground: Object contains unknown field `frame_rate`",
        ),
        ("", ("ground", "--rate", "-5"), "ground", UsageError, "--rate -5.0: Expected `float` >= 1"),
        (
            "",
            ("ground", "--size", "20x9000"),
            "ground",
            SystemExit,
            "argument --size: size '20x9000' out of range",
        ),
        (
            "servo:\n  robot: {type: ur}\n",
            ("servo",),
            "servo",
            ConfigError,
            "servo.robot: a UR arm needs its host",
        ),
        (
            "servo:\n  robot: {type: kuka}\n",
            ("servo",),
            "servo",
            ConfigError,
            "servo.robot.type: Invalid value 'kuka'",
        ),
        ("", ("servo", "--lam", "0"), "servo", UsageError, "--lam 0.0: Expected `float` > 0"),
        ("", ("servo", "--robot", "abb"), "servo", SystemExit, "argument --robot: 'abb': sim or ur:HOST"),
        ("servo:\n  cell: a/b\n", ("servo",), "servo", ConfigError, "id 'a/b' must be"),
        (
            "",
            ("stereo", "source", "--quality", "0"),
            "stereo_source",
            UsageError,
            "--quality 0: Expected `int` >= 1",
        ),
        ("operator:\n  http: [1]\n", ("operator",), "operator", ConfigError, "operator.http: Expected `str`"),
    ],
)
def test_a_bad_key_or_flag_is_named(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    *,
    text: str,
    argv: tuple[str, ...],
    section: str,
    error: type[Exception],
    message: str,
) -> None:
    if error is SystemExit:  # argparse's own check of the flag's type: a line naming it, exit status 2
        with pytest.raises(SystemExit) as stopped:
            rig(tmp_path, text, *argv, section=section)
        assert stopped.value.code == 2 and message in capsys.readouterr().err
        return
    with pytest.raises(error) as caught:
        rig(tmp_path, text, *argv, section=section)
    assert message in str(caught.value)


def test_the_example_file_spells_out_the_defaults_of_every_section() -> None:
    """``deploy/rigs/example.yaml`` documents each service's section: what it says is what the flags'
    defaults are, so a user who copies it changes only what they mean to."""
    example = load_rig(Path(__file__).resolve().parents[3] / "deploy" / "rigs" / "example.yaml")
    for section in ("ground", "operator", "servo", "stereo_source"):
        assert getattr(example, section) == getattr(RigConfig(), section), section


def test_the_ground_sections_bounds_are_the_services_own() -> None:
    """The file, the flags and the ground service take exactly the same: the service checks the section
    it is given by the section's own constraints, and has no checks of its own."""
    assert MODES == DISPLAY_MODES
    rig = RigConfig()
    for field, bad, good in (("look_ahead", 0.21, 0.2), ("rate", 0.5, 1.0), ("delay", 10.5, 10.0)):
        with pytest.raises(ConfigError, match=field):
            convert({field: bad}, GroundConfig, source="ground")
        with pytest.raises(ConfigError, match=f"ground: {field}"):
            GroundService(
                msgspec.structs.replace(rig, ground=msgspec.structs.replace(rig.ground, **{field: bad}))
            )
        section = convert({field: good}, GroundConfig, source="ground")
        assert getattr(GroundService(msgspec.structs.replace(rig, ground=section)).settings, field) == good
