"""The files of ``deploy/`` that tests do not run otherwise: the systemd units are units systemd accepts,
each starting a teleview command line teleview accepts with files that exist in ``deploy/``; the Jetson's
rig file is a rig teleview reads."""

from __future__ import annotations

import configparser
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from teleview.common.cli import build_parser
from teleview.common.devices import GstreamerCamera, MavlinkGimbal
from teleview.common.rig import load_rig

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
UNITS = sorted((DEPLOY / "systemd").glob("*.service"))
#: What the units read under /etc/teleview, and where deploy/ has it.
INSTALLED = {
    "/etc/teleview/rig.yaml": DEPLOY / "jetson" / "rig.yaml",
    "/etc/teleview/cell.yaml": DEPLOY / "rigs" / "example.yaml",
    **{f"/etc/teleview/zenoh/{p.name}": p for p in (DEPLOY / "zenoh").glob("*.json5")},
}


def unit(path: Path) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read(path)
    return parser


def test_there_is_a_unit_per_service() -> None:
    assert [p.stem for p in UNITS] == [
        f"teleview-{s}" for s in ("ground", "onboard", "operator", "router", "servo")
    ]


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.stem)
def test_each_unit_restarts_stops_with_sigint_and_runs_a_command_teleview_takes(path: Path) -> None:
    service = unit(path)["Service"]
    assert service["Restart"] == "on-failure" and service["KillSignal"] == "SIGINT"
    assert service["User"] == "teleview"
    argv = shlex.split(service["ExecStart"])
    assert argv[0] == "/opt/teleview/.venv/bin/teleview"
    args = build_parser().parse_args(argv[1:])  # SystemExit(2) on an option it does not know
    for value in vars(args).values():
        if isinstance(value, str) and value.startswith("/etc/teleview/"):
            assert value in INSTALLED and INSTALLED[value].exists(), f"{path.name}: {value} is in no step"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_accepts_the_units(tmp_path: Path) -> None:
    teleview = Path(sys.executable).parent / "teleview"
    for path in UNITS:  # the install path, /opt/teleview, is not this machine's: ours stands in
        (tmp_path / path.name).write_text(
            path.read_text().replace("/opt/teleview/.venv/bin/teleview", str(teleview))
        )
    done = subprocess.run(
        ["systemd-analyze", "verify", *sorted(str(p) for p in tmp_path.iterdir())],
        capture_output=True,
        text=True,
        check=False,
    )
    # What it says about this machine rather than the units: no user teleview, no mavlink-router here.
    complaints = [
        line
        for line in (done.stdout + done.stderr).splitlines()
        if line.strip() and "mavlink-router.service" not in line and "User" not in line
    ]
    assert done.returncode == 0 and not complaints, "\n".join(complaints)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.stem)
def test_each_unit_is_hardened(path: Path) -> None:
    """systemd's own exposure score of the unit, offline: under 3.0 ("OK"; a unit with no hardening
    scores 9.6, ours scored 8.5 before it was hardened)."""
    done = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", "--no-pager", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    found = re.search(r"Overall exposure level for \S+: ([\d.]+)", done.stdout)
    assert found is not None, done.stdout[-2000:] + done.stderr
    assert float(found.group(1)) <= 3.0, done.stdout


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.stem)
def test_each_unit_is_watched_by_systemd(path: Path) -> None:
    """Each service tells systemd when it is up and beats while it lives (teleview.common.sd_notify);
    the unit waits for the one and restarts it when the other stops."""
    service = unit(path)["Service"]
    assert service["Type"] == "notify" and service["NotifyAccess"] == "main"
    assert 5 <= int(service["WatchdogSec"]) <= 60


def test_the_jetson_rig_file_is_a_rig_with_its_cameras_and_gimbal() -> None:
    rig = load_rig(DEPLOY / "jetson" / "rig.yaml")
    assert (
        isinstance(rig.onboard.ptz, GstreamerCamera)
        and "nvv4l2h264enc name=encoder" in rig.onboard.ptz.pipeline
    )
    assert isinstance(rig.onboard.omni, GstreamerCamera) and "/dev/teleview-omni" in rig.onboard.omni.pipeline
    assert (
        isinstance(rig.onboard.gimbal, MavlinkGimbal) and rig.onboard.gimbal.endpoint == "udp:127.0.0.1:14560"
    )
    rules = (DEPLOY / "jetson" / "99-teleview-cameras.rules").read_text()
    assert 'SYMLINK+="teleview-omni"' in rules and 'KERNEL=="ttyTHS1"' in rules
    router = (DEPLOY / "jetson" / "mavlink-router.conf").read_text()
    assert "Device = /dev/ttyTHS1" in router and "Baud = 921600" in router and "Port = 14560" in router
