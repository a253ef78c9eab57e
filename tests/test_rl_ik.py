"""IK of any robot model (no PyBullet): every branch within the tolerance and the joint limits, on
both built-in robots and URDF arms (the 4-joint test arm with a prismatic and a continuous joint,
and pybullet_data's KUKA iiwa), and the approach-line filter."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.rl.ik import (DISTINCT_RAD, IK_TOLERANCE_M, approach_lines, ik_branches, ik_from_seed, joint_gap,
                           line_points, solve_ik)
from armtwin.urdf import load_robot, load_urdf

from _arms import arm4_urdf, external_urdf

ROBOTS = ["hebi-rrr", "makeblock-rrp", "arm4", "kuka"]


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    out = {name: load_robot(name).model() for name in ("hebi-rrr", "makeblock-rrp")}
    out["arm4"] = load_urdf(arm4_urdf(tmp_path_factory.mktemp("arm4")))
    out["kuka"] = load_urdf(external_urdf("kuka"))
    return out


def _scale(model):
    return np.where(np.array([t == "prismatic" for t in model.joint_types]), 0.1, 1.0)


def reachable_targets(model, n, seed):
    rng = np.random.default_rng(seed)
    Q = rng.uniform(model.lower, model.upper, (n, model.nq))
    return Q, model.tcp(Q)


@pytest.mark.parametrize("name", ROBOTS)
def test_every_branch_reaches_the_target_within_the_limits(name, models):
    model = models[name]
    Q, targets = reachable_targets(model, 6, seed=7)
    for q_true, x in zip(Q, targets):
        b = ik_branches(model, x, n_seeds=24)
        assert len(b) >= 1
        err = np.linalg.norm(model.tcp(b.q) - x, axis=1)
        assert np.all(err <= IK_TOLERANCE_M) and np.allclose(err, b.error, atol=1e-12)
        assert np.all(model.within_limits(b.q))
        cont = np.asarray(model.continuous)
        assert np.all((b.q[:, cont] >= -np.pi) & (b.q[:, cont] < np.pi))
        # distinct: every pair differs by more than the branch threshold in some joint
        scale = np.where(np.array([t == "prismatic" for t in model.joint_types]), 0.1, 1.0) * DISTINCT_RAD
        for i in range(len(b)):
            for j in range(i):
                assert np.any(joint_gap(model, b.q[i], b.q[j]) > scale)
        assert b.nearest_error <= b.error.min() + 1e-15


@pytest.mark.parametrize("name", ["hebi-rrr", "makeblock-rrp"])
def test_three_joint_arms_find_every_branch(name, models):
    """Against brute force: every joint state of a dense random sample whose TCP lies within 1 cm of
    the target, refined onto the target within the limits, is one of the branches (a 3-joint arm has
    a few isolated ones)."""
    model = models[name]
    rng = np.random.default_rng(5)
    Q = rng.uniform(model.lower, model.upper, (300_000, 3))
    T = model.tcp(Q)
    for x in model.tcp(rng.uniform(model.lower, model.upper, (3, 3))):
        b = ik_branches(model, x)
        near, err = solve_ik(model, x, Q[np.linalg.norm(T - x, axis=1) < 0.01])
        near = near[err <= IK_TOLERANCE_M]
        assert len(near) >= 3
        gaps = np.array([(joint_gap(model, b.q, qn) / _scale(model)).max(axis=1).min() for qn in near])
        assert np.all(gaps < DISTINCT_RAD), gaps.max()


def test_redundant_arm_branches_are_many_and_nearest_home_first(models):
    model = models["kuka"]
    x = model.tcp(np.array([0.3, 0.8, -0.2, -1.1, 0.4, 0.6, 0.0]))
    b = ik_branches(model, x, n_seeds=16)
    assert len(b) >= 8                            # a 7-joint arm reaches a point in a continuum of ways
    dist = joint_gap(model, b.q, np.zeros(7)).sum(axis=1)
    assert np.all(np.diff(dist) >= -1e-12)         # nearest the home pose (zero) first
    near = ik_branches(model, x, n_seeds=16, prefer=b.q[-1])
    assert np.allclose(near.q[0], b.q[-1])


@pytest.mark.parametrize("name", ROBOTS)
def test_out_of_reach_has_no_branch_and_says_how_near(name, models):
    model = models[name]
    b = ik_branches(model, [3.0, 0.0, 0.5], n_seeds=8)
    assert len(b) == 0 and b.q.shape == (0, model.nq)
    assert b.nearest_error > 1.0
    assert np.linalg.norm(model.tcp(b.nearest_q) - [3.0, 0.0, 0.5]) == pytest.approx(b.nearest_error)


@pytest.mark.parametrize("name", ROBOTS)
def test_a_seed_gives_its_own_branch(name, models):
    model = models[name]
    Q, targets = reachable_targets(model, 4, seed=3)
    rng = np.random.default_rng(0)
    for q_true, x in zip(Q, targets):
        seed_q = np.clip(q_true + rng.normal(0, 0.02, model.nq), model.lower, model.upper)
        q = ik_from_seed(model, x, seed_q)
        assert q is not None and np.linalg.norm(model.tcp(q) - x) <= IK_TOLERANCE_M
        assert np.all(joint_gap(model, q, q_true) < 0.2)
    assert ik_from_seed(model, [3.0, 0.0, 0.5], Q[0]) is None


def test_joint_limits_hold_while_solving(models):
    """A target that wants joint 2 beyond its limit: the solution stays inside (the active set),
    and the error is that of the nearest reachable point."""
    model = models["hebi-rrr"]
    Q, err = solve_ik(model, [0.0, 0.0, 0.8], np.tile(np.array([0.0, 0.3, 0.0]), (3, 1)))
    assert np.all(model.within_limits(Q)) and np.all(err > 0.1)


@pytest.mark.parametrize("name", ["hebi-rrr", "makeblock-rrp", "kuka"])
def test_approach_lines_follow_the_whole_line(name, models):
    model = models[name]
    ps_home = {"hebi-rrr": [0.3, -0.1, 0.1], "makeblock-rrp": [0.15, -0.06, -0.10]}
    point = np.array(ps_home.get(name, [0.5, 0.1, 0.3]))
    height = 0.04 if name == "makeblock-rrp" else 0.08
    lines = approach_lines(model, point, height, spacing=0.005)
    assert lines
    for ln in lines:
        assert np.allclose(ln.points[0], point + [0, 0, height]) and np.allclose(ln.points[-1], point)
        assert np.all(np.linalg.norm(model.tcp(ln.q) - ln.points, axis=1) <= IK_TOLERANCE_M)
        assert np.allclose(ln.error, np.linalg.norm(model.tcp(ln.q) - ln.points, axis=1), atol=1e-12)
        assert np.all(model.within_limits(ln.q))
        assert np.all(joint_gap(model, ln.q[1:], ln.q[:-1]) <= 0.2 * np.where(
            np.array([t == "prismatic" for t in model.joint_types]), 0.1, 1.0) + 1e-12)
    # the lines start from distinct branches at the point
    assert len({tuple(np.round(ln.q[-1], 3)) for ln in lines}) == len(lines)


def test_a_line_that_leaves_the_workspace_keeps_no_branch(models):
    model = models["hebi-rrr"]
    point = model.tcp(np.array([0.0, 0.55, -0.35]))            # near the full stretch, in front
    assert approach_lines(model, point, 0.01)
    assert approach_lines(model, point, 1.0) == []             # the top of the line is out of reach
    # ... and the branch filter is the line's: every branch at the point itself is still there
    assert len(ik_branches(model, point)) >= 1


def test_line_points_and_bad_input():
    P = line_points([0.1, 0.2, 0.3], 0.02, spacing=0.005)
    assert P.shape == (5, 3) and np.allclose(P[0], [0.1, 0.2, 0.32]) and np.allclose(P[-1], [0.1, 0.2, 0.3])
    assert np.allclose(line_points([0, 0, 0], 0.1, direction=(1, 0, 0), spacing=0.1)[0], [0.1, 0, 0])
    with pytest.raises(ArmtwinError, match="height > 0 m"):
        line_points([0, 0, 0], -0.1)
    with pytest.raises(ArmtwinError, match="non-zero finite vector"):
        line_points([0, 0, 0], 0.1, direction=(0, 0, 0))
    with pytest.raises(ArmtwinError, match="IK target must be finite"):
        ik_branches(load_robot("hebi-rrr").model(), [np.nan, 0, 0])
