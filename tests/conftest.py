"""Fixtures shared by the test modules."""

import os

import pybullet as p
import pytest
from hypothesis import settings

from uncle_exec.robot import RobotModel

# Property tests draw their examples from a fixed seed, so every run (and CI) checks the same cases; a new case is
# explored by running with HYPOTHESIS_PROFILE=explore.
settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    """The composed Z1 harvester (loaded once per process)."""
    return RobotModel.load()


@pytest.fixture()
def client():
    """A fresh PyBullet DIRECT client, disconnected afterwards."""
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)
