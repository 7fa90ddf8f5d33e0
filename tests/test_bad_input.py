"""The bad-input path of every command: one line on stderr naming the flag, key or file, and exit status 2
(``teleview`` run in this process: the input is refused before anything starts). A command added without
a case here fails :func:`test_every_command_has_a_case`."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import pytest

from teleview.common.cli import build_parser, main

MISSING = "/dev/null/teleview"  # under a file: not even root can make it
#: Per command: its arguments (``{tmp}``: a fresh folder) and what its error line must name.
CASES: dict[str, tuple[list[str], str]] = {
    "onboard": (["--config", f"{MISSING}/rig.yaml"], f"{MISSING}/rig.yaml: cannot read"),
    "sim-gimbal": (["--listen", "udp:127.0.0.1:99999"], "99999"),
    "bench onboard": (["--duration", "0"], "--duration"),
    "bench compositor": (["--iterations", "1"], "--iterations must be at least 5"),
    "bench codec": (["--seconds", "0"], "--seconds must be within"),
    "bench ground": (["--pan", "500"], "--pan must be within"),
    "bench demo": (["--duration", "1"], "--duration must be within 5..3600"),
    "bench motion-to-photon": (["--presses", "0"], "--presses"),
    "bench tls": (["--seconds", "0"], "--seconds"),
    "bench fidelity": (["--profile", "moon"], "--profile: unknown profile 'moon'"),
    "bench servo-vision": (["--pairs", "0"], "--pairs must be at least 1"),
    "bench stereo": (["--repeat", "0"], "--repeat must be at least 1"),
    "ground": (["--rate", "-5"], "--rate -5.0: Expected `float` >= 1"),
    "record": (["{tmp}/out.mcap", "--duration", "0"], "--duration must be within"),
    "replay": ([f"{MISSING}/in.mcap"], f"{MISSING}/in.mcap"),
    "eval prediction": (["--scene-image", f"{MISSING}/scene.png", "--no-progress"], f"{MISSING}/scene.png"),
    "eval servo": (["--plots", f"{MISSING}/plots", "--no-progress"], f"{MISSING}/plots"),
    "operator": (["--http", "nowhere"], "--http (operator.http) must be HOST:PORT"),
    "demo": (["--delay", "-1"], "--delay"),
    "servo": (["--lam", "0"], "--lam 0.0: Expected `float` > 0"),
    "servo teach": ([f"{MISSING}/goal.png", "--at", "1,1", "--out", "{tmp}/t.yaml"], f"{MISSING}/goal.png"),
    "servo start": (["--config", f"{MISSING}/cell.yaml"], f"{MISSING}/cell.yaml: cannot read"),
    "servo stop": (["--config", f"{MISSING}/cell.yaml"], f"{MISSING}/cell.yaml: cannot read"),
    "servo goal": (["1,2"], "expected six numbers x,y,z,rx,ry,rz, got 2"),
    "servo-sim-vision": (["--vision-delay", "-1"], "--vision-delay must be within 0..60"),
    "stereo disparity": (
        [f"{MISSING}/l.png", f"{MISSING}/r.png", "--out", "{tmp}/d.npy"],
        f"{MISSING}/l.png",
    ),
    "stereo source": (["--quality", "0"], "--quality 0: Expected `int` >= 1"),
    "stereo snapshot": (
        ["--out", "{tmp}/pair.unknown", "--size", "64x48"],
        "cannot write {tmp}/pair.unknown",
    ),
    "netem proxy": (["--link", "nonsense"], "--link 'nonsense'"),
    "netem set": (["--api", "http://127.0.0.1:9", "--latency-ms", "-5"], "latency"),
    "netem outage": (["--api", "http://127.0.0.1:9", "--", "-1"], "outage of -1.0 s: must not be negative"),
    "netem profiles": (["--nonsense"], "unrecognized arguments: --nonsense"),
    "router": (["--config", f"{MISSING}/router.json5"], f"--config {MISSING}/router.json5: Not a directory"),
    "deploy certs": (["--out", "{tmp}/certs", "--hosts", "ca"], "--hosts: 'ca' is not a host name"),
    "deploy router-config": (["--vehicle", "uav1"], "--vehicle"),
    "calibrate capture": (["--sim", "--board", "dots:3x3,1", "--out", "{tmp}/v"], "--board"),
    "calibrate fisheye": (["--views", "{tmp}/none", "--out", "{tmp}/r.yaml"], "no PNG or JPEG views"),
    "study simulate": (
        ["--results", "{tmp}/r.jsonl", "--operators", "nobody"],
        "--operators: no model nobody",
    ),
    "study report": (["{tmp}/none.jsonl", "--out", "{tmp}/rep"], "none.jsonl does not exist"),
    "study run": (
        ["--protocol", "{tmp}/none.yaml", "--participant", "B", "--results", "{tmp}/r.jsonl"],
        "none.yaml: cannot read",
    ),
    "study targets": (["--dpi", "5", "--out", "{tmp}/t"], "--dpi must be within 30..1200"),
    "calibrate ptz": (["--views", "{tmp}/none", "--out", "{tmp}/r.yaml"], "no PNG or JPEG views"),
    "calibrate extrinsics": (["--views", "{tmp}/none", "--out", "{tmp}/r.yaml"], "no capture.json"),
    "calibrate stereo": (["--views", "{tmp}/none", "--out", "{tmp}/s.yaml"], "no left_NNN/right_NNN views"),
}


def leaves(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> Iterator[str]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if parser.get_default("run") is not None:
        yield " ".join(prefix)
    for sub in subs:
        for name, child in sub.choices.items():
            yield from leaves(child, (*prefix, name))


def test_every_command_has_a_case() -> None:
    assert set(leaves(build_parser())) == set(CASES)


@pytest.mark.parametrize("command", sorted(CASES))
def test_bad_input_is_one_line_naming_it_and_exit_2(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv, named = CASES[command]
    args = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        status = main([*command.split(), *args])
    except SystemExit as exc:  # argparse's own checks
        status = exc.code  # type: ignore[assignment]
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "error" in line]
    assert status == 2, (status, err)
    assert len(lines) == 1 and named.replace("{tmp}", str(tmp_path)) in lines[0], err
