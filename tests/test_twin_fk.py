"""Regression: twin FK (PyBullet, link ``tcp``) against the symbolic model, both families.

PyBullet's Python API hands link states over in single precision (every coordinate it returns
is a float32 value, checked below), so twin and model can agree only to float32 resolution:
a few 1e-8 m at arm scale. The bound asserted is four float32 epsilons times the arm's size
(the sum of its lengths), i.e. the twin is exact up to the API's rounding. The symbolic model and yourdfpy agree to 1e-9 m
(tests/test_urdf_kinematics.py).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armtwin.urdf import load_params

from _strategies import lengths_strategy

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


EPS32 = float(np.finfo(np.float32).eps)


def float32_bound(ps):
    """Four float32 epsilons of the arm's size: what single-precision link frames can resolve."""
    return 4 * EPS32 * float(np.abs(ps.p).sum())


@pytest.mark.parametrize("name", ROBOTS)
def test_zero_pose_gives_spec_closed_form(name, make_twin):
    ps = load_params(name)
    twin = make_twin(ps)
    L = ps.lengths
    expected = [L["l2"] + L["l3"], -L["o1"], L["l1"]] if name == "hebi-rrr" else [L["l1"] + L["l2"] + L["l3"], 0, L["l4"]]
    tcp = twin.tcp([0, 0, 0])
    assert np.all(np.abs(tcp - expected) <= float32_bound(ps))


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_twin_tcp_equals_symbolic_fk(name, data, make_twin):
    ps = load_params(name)
    ps = ps.with_lengths(data.draw(lengths_strategy(ps.family)))
    seed = data.draw(st.integers(0, 2**31))
    Q = np.random.default_rng(seed).uniform(ps.lower, ps.upper, size=(60, 3))
    twin = make_twin(ps)
    _, tcp = twin.check_batch(Q)
    sym = ps.tcp(Q)
    assert np.abs(tcp - sym).max() <= float32_bound(ps)


@pytest.mark.parametrize("name", ROBOTS)
def test_500_states_and_the_float32_handover(name, make_twin, rng):
    ps = load_params(name)
    Q = rng.uniform(ps.lower, ps.upper, size=(600, 3))
    twin = make_twin(ps)
    tcp = np.array([twin.tcp(q) for q in Q])
    sym = ps.tcp(Q)
    err = np.abs(tcp - sym)
    assert err.max() < 1e-7
    assert err.max() <= float32_bound(ps)
    # the residual error is the API's rounding: the twin's numbers are float32 values
    np.testing.assert_array_equal(tcp.astype(np.float32).astype(float), tcp)
