from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from teleview.common.config import ConfigError
from teleview.common.rig import RigConfig, load_rig

EXAMPLE = Path(__file__).resolve().parents[3] / "deploy" / "rigs" / "example.yaml"


def test_defaults_are_the_seed_rig() -> None:
    rig = load_rig(None)
    assert rig.vehicle == "uav1"
    assert (rig.ptz.width, rig.ptz.height, rig.ptz.focal_min_mm, rig.ptz.focal_max_mm) == (
        1920,
        1080,
        5.0,
        50.0,
    )
    omni = rig.omni.camera()
    assert (omni.width, omni.height) == (3008, 1504)
    # The seed's o_t_p = [12.7, 152, 267] mm: the PTZ centre (body origin) seen from the omni frame.
    o_t_p = rig.omni.r_bo().T @ (np.zeros(3) - rig.omni.t_bo())
    assert np.allclose(o_t_p * 1000, [12.7, 152, 267])


def test_example_rig_file_loads_to_the_defaults() -> None:
    rig = load_rig(EXAMPLE)
    default = RigConfig()
    assert rig.ptz == default.ptz and rig.operator == default.operator
    assert np.allclose(rig.omni.t_bo(), default.omni.t_bo())
    assert rig.omni.front.fx == pytest.approx(default.omni.front.fx, rel=1e-5)


@pytest.mark.parametrize(
    ("text", "key", "problem"),
    [
        ("ptz:\n  width: -3\n", "ptz.width", ">= 1"),
        ("ptz:\n  widht: 1920\n", "ptz", "unknown field `widht`"),
        ("ptz:\n  focal_min_mm: 20\n  focal_max_mm: 10\n", "ptz", "below focal_min_mm"),
        ("omni:\n  t_bo_m: [1, 2]\n", "omni.t_bo_m", "length 3"),
        ("omni:\n  model: mirror\n", "omni", "'mirror' is not one of dual_fisheye, fisheye"),
        ("omni:\n  front:\n    k: [-0.5, 0, 0, 0]\n", "omni.front", "not monotonic"),
        ("vehicle: [1]\n", "vehicle", "Expected `str`"),
        (
            "ptz:\n  zoom_table: [{zoom_mm: 10, fx: 3000, fy: 3000, cx: 960, cy: 540}]\n",
            "ptz",
            "calibrated zoom steps must be two or more, increasing",
        ),
        ("onboard:\n  sim_board: {board: 'dots:3x3,1'}\n", "onboard.sim_board", "board 'dots:3x3,1'"),
        ("operator:\n  full_stick_deg_s: 0\n", "operator.full_stick_deg_s", "> 0"),
        (
            "operator:\n  full_stick_deg_s: 200\n",
            "(top level)",
            "operator.full_stick_deg_s 200 is beyond the onboard rate limits",
        ),
    ],
)
def test_bad_values_name_the_file_and_key(tmp_path: Path, text: str, key: str, problem: str) -> None:
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_rig(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}:"), message
    assert problem in message


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_rig(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("ptz: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_rig(bad)
    listy = tmp_path / "list.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_rig(listy)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_rig(empty) == RigConfig()
