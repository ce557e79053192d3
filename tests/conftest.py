"""Fixtures shared by the test modules."""

import pybullet as p
import pytest

from uncle_exec.robot import RobotModel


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
