"""Shared fixtures: the built-in world and rig, made once per test session."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from teleview.common.rig import RigConfig
from teleview.harness import processes
from teleview.harness.processes import Process
from teleview.sim.world import World, default_world


@pytest.fixture(scope="session")
def world() -> World:
    return default_world()


@pytest.fixture(scope="session")
def rig() -> RigConfig:
    return RigConfig()


@pytest.fixture(scope="session", autouse=True)
def _no_process_outlives_the_run() -> Iterator[None]:
    yield
    Process.stop_all()


#: One Toxiproxy for the whole run; each test makes its own proxies.
toxiproxy = pytest.fixture(scope="session")(processes.toxiproxy_server)
