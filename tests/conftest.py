"""Shared fixtures: one session-scoped PyBullet DIRECT client, twins built on it, markers."""

from __future__ import annotations

import numpy as np
import pytest


def pytest_addoption(parser):
    parser.addoption("--hardware", action="store_true", default=False,
                     help="run tests marked 'hardware' (a real arm must be attached)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs a real arm: run with pytest --hardware")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def bullet_client():
    """One PyBullet DIRECT client for the whole test session."""
    from armtwin.twin._bullet import pb

    cid = pb.connect(pb.DIRECT)
    yield cid
    pb.disconnect(physicsClientId=cid)


@pytest.fixture
def make_twin(bullet_client):
    """Factory: ``make_twin(ps, scene=None)`` builds a Twin on the session client.

    The client holds one twin at a time: building a new one resets the simulation.
    """
    from armtwin.twin import Twin

    def factory(ps, scene=None, **kw):
        return Twin(ps, scene, client=bullet_client, **kw)

    return factory


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
