"""Shared fixtures: the built-in world and rig, made once per test session."""

from __future__ import annotations

import pytest

from teleview.common.rig import RigConfig
from teleview.onboard.camera.sim_world import World, default_world


@pytest.fixture(scope="session")
def world() -> World:
    return default_world()


@pytest.fixture(scope="session")
def rig() -> RigConfig:
    return RigConfig()
