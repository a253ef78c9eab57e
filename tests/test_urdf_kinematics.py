"""Symbolic FK against the closed forms of docs/kinematics.md and against yourdfpy on the generated URDF (no PyBullet)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.urdf import FAMILIES, load_params

from _strategies import lengths_strategy

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


def test_zero_pose_closed_forms():
    rrr, rrp = FAMILIES["rrr"], FAMILIES["rrp"]
    l1, l2, l3, o1 = 0.1, 0.2, 0.3, 0.04
    np.testing.assert_allclose(rrr.fk([0, 0, 0], [l1, l2, l3, o1]), [l2 + l3, -o1, l1], atol=1e-15)
    np.testing.assert_allclose(rrp.fk([0, 0, 0], [l1, l2, l3, -0.04]), [l1 + l2 + l3, 0, -0.04], atol=1e-15)


def test_sympy_expression_is_linear_in_the_lengths():
    for fam in FAMILIES.values():
        for expr in fam.tcp_expr:
            for p in fam.p_symbols:
                assert sp.simplify(sp.diff(expr, p, 2)) == 0


def test_papers_table_2a_point_p1():
    ps = load_params("hebi-rrr")
    np.testing.assert_allclose(ps.tcp([1.06, 0.59, -0.88]), [0.229, 0.324, 0.109], atol=1.5e-3)


def test_fk_is_vectorised_and_broadcasts(rng):
    fam = FAMILIES["rrr"]
    Q = rng.uniform(-1, 1, size=(7, 3))
    P = rng.uniform(0.05, 0.3, size=(7, 4))
    batched = fam.fk(Q, P)
    single = np.array([fam.fk(q, p) for q, p in zip(Q, P)])
    np.testing.assert_allclose(batched, single, atol=1e-15)
    assert fam.fk(Q, P[0]).shape == (7, 3)


def _yourdfpy_tcp(urdf_text, qs):
    import yourdfpy

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "robot.urdf"
        path.write_text(urdf_text)
        robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
        out = []
        for q in qs:
            robot.update_cfg(dict(zip(["joint1", "joint2", "joint3"], q)))
            out.append(robot.get_transform("tcp", "base_link")[:3, 3])
    return np.array(out)


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=12, deadline=None)
@given(data=st.data())
def test_yourdfpy_fk_equals_symbolic_fk(name, data):
    ps = load_params(name)
    ps = ps.with_lengths(data.draw(lengths_strategy(ps.family)))
    seed = data.draw(st.integers(0, 2**31))
    qs = np.random.default_rng(seed).uniform(ps.lower, ps.upper, size=(50, 3))
    np.testing.assert_allclose(_yourdfpy_tcp(ps.urdf(), qs), ps.tcp(qs), rtol=0, atol=1e-9)
