"""``--zenoh-config FILE``: a Zenoh JSON5 file under teleview's own settings. What we set wins (scouting
off, the link tuning), the endpoints and mode given on the command line win when given, and the rest of
the file (TLS, access, lease) stays; a bad file is named."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from teleview.common import keys, messages
from teleview.common.config import ConfigError
from teleview.common.session import session_config
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "zenoh.json5"
    path.write_text(text)
    return str(path)


def test_the_file_lies_under_our_settings(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """{
          // a client of the ground station's router
          mode: "client",
          connect: { endpoints: ["tcp/127.0.0.1:7000"] },
          scouting: { multicast: { enabled: true } },
          transport: { link: { tx: { lease: 5000 } } },
        }""",
    )
    cfg = session_config(zenoh_config=path)
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7000"]
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 5000  # the file's own
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False  # ours wins
    flags = session_config(zenoh_config=path, connect=["tcp/127.0.0.1:7001"], listen=["tcp/127.0.0.1:0"])
    assert json.loads(flags.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7001"]
    assert json.loads(flags.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(session_config().get_json("mode")) == "peer"  # no file: a peer


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{ nonsense: 1 }", "unknown field `nonsense`"),
        ("{ mode: ", "expected array"),
        (None, "No such file or directory"),
    ],
)
def test_a_bad_file_is_named(tmp_path: Path, text: str | None, message: str) -> None:
    path = write(tmp_path, text) if text is not None else str(tmp_path / "missing.json5")
    with pytest.raises(ConfigError, match=f"--zenoh-config {path}: .*{message}"):
        session_config(zenoh_config=path)


def test_a_service_listens_where_its_zenoh_config_says(tmp_path: Path) -> None:
    """The ground, given only the file: a probe reaches it there and hears its health."""
    endpoint = f"tcp/{LOOPBACK}:{free_port()}"
    path = write(tmp_path, json.dumps({"listen": {"endpoints": [endpoint]}}))
    ground = Process(["ground", "--zenoh-config", path, "--id", "uav5", "--rate", "10", "--size", "320x180"])
    probe = Probe([endpoint])
    health = keys.health("uav5", "ground")
    try:
        ground.wait_for("ground uav5: up", 60)
        probe.watch(health)
        probe.wait_until(lambda: bool(probe.since(health, 0)), 20, "the ground's health")
        assert messages.decode(probe.since(health, 0)[-1][1], messages.Health).service == "ground"
    finally:
        probe.close()
        ground.stop()
