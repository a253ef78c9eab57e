"""The exact final approach (issue 22, section 1): plans end at the target, not at the nearest
grid state — the goal region of the table (arrays and callables), train/run, pick-place over
every IK branch, and the Gymnasium environments' exact step — on both built-in robots."""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import armtwin  # noqa: F401  (registers the environments)
from armtwin.cli import main
from armtwin.errors import ArmtwinError
from armtwin.rl import Grid
from armtwin.rl.approach import ExactGoal, approach_from_arrays, approach_states
from armtwin.rl.ik import IK_TOLERANCE_M
from armtwin.rl.planners import shortest_path

from _npz import edited_npz

ROBOTS = ("hebi-rrr", "makeblock-rrp")
GOALS = {"hebi-rrr": ("0.3", "0", "0.2"), "makeblock-rrp": ("0.17", "0.05", "-0.09")}


# ------------------------------------------------------------------ arrays and callables
def _unit_grid(bins=5):
    return Grid(np.zeros(3), np.ones(3), bins)


def test_approach_states_join_each_branch_from_free_states_on_free_segments():
    """A wall at x0 = 0.55 blocks every segment that crosses it; a state joins the nearest branch
    its segment reaches, nowhere else."""
    grid = _unit_grid()
    collides = np.zeros(grid.n_states, dtype=bool)
    collides[grid.nearest(np.array([0.5, 0.5, 0.5]))] = True                  # one colliding neighbour
    branches = np.array([[0.4, 0.5, 0.5], [0.9, 0.1, 0.1]])
    goal = ExactGoal(target=np.zeros(3), q=branches, error=np.zeros(2), found=3)

    def crosses(a, b):
        return bool((a[0] - 0.55) * (b[0] - 0.55) < 0)

    ap = approach_states(grid, collides, goal, crosses, radius=1, tries=27)
    states = np.flatnonzero(ap.mask)
    assert len(states) > 0 and not collides[states].any()
    for s in states:
        q, k = grid.q(s), int(ap.branch[s])
        assert not crosses(q, branches[k])
        assert np.all(np.abs(q - branches[k]) <= grid.step_size + 1e-12)   # within one step (radius 1)
    # a state next to both branches joins the nearer one
    assert set(ap.branch[states].tolist()) == {0, 1}
    np.testing.assert_allclose(ap.finish(np.zeros((1, 3)), int(states[0]))[-1], branches[ap.branch[states[0]]])


def test_no_branch_that_connects_is_one_error_naming_why():
    grid = _unit_grid()
    goal = ExactGoal(target=np.array([0.1, 0.2, 0.3]), q=np.array([[0.4, 0.5, 0.5]]), error=np.zeros(1), found=2)
    with pytest.raises(ArmtwinError, match="no free IK branch of .* connects to the grid: the straight segments"):
        approach_states(grid, np.zeros(grid.n_states, dtype=bool), goal, lambda a, b: True)
    with pytest.raises(ArmtwinError, match="has a free grid state within 3 steps per joint"):
        approach_states(grid, np.ones(grid.n_states, dtype=bool), goal, lambda a, b: False)


def test_a_stored_approach_must_reach_the_goal():
    grid = _unit_grid()
    mask = np.zeros(grid.n_states, dtype=bool)
    mask[[3, 7]] = True
    q = np.array([[0.2, 0.2, 0.2]])

    def tcp(Q):
        return np.asarray(Q, dtype=float)                      # the identity "arm": its TCP is q

    ap = approach_from_arrays(grid, mask, q[0], q, np.array([0, 0], dtype=np.int16), tcp)
    assert ap.q_exact(7).tolist() == q[0].tolist() and ap.n_states == 2
    with pytest.raises(ValueError, match="misses the goal"):
        approach_from_arrays(grid, mask, q[0] + 0.001, q, np.array([0, 0], dtype=np.int16), tcp)
    with pytest.raises(ValueError, match="one branch 0..0 per goal state"):
        approach_from_arrays(grid, mask, q[0], q, np.array([0, 1], dtype=np.int16), tcp)


# ------------------------------------------------------------------ train and run
@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("bins", ["24", "10"])
def test_train_then_run_ends_exactly_at_the_goal(robot, bins, tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["train", robot, "--goal", *GOALS[robot], "--bins", bins, "-o", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["exact"] and s["mode"] == "table" and s["home_reaches_goal"]
    assert 1 <= s["free_branches"] <= s["ik_branches"] and s["goal_states"] >= 1
    assert s["goal_tcp_error_m"] <= IK_TOLERANCE_M
    assert main(["run", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    goal = np.array(GOALS[robot], dtype=float)
    assert r["reached"] and r["exact"] and not r["collided"]
    # the twin's float32 TCP at the IK branch: far below the grid's resolution (cm at 10 bins)
    assert np.linalg.norm(np.array(r["final_tcp"]) - goal) <= IK_TOLERANCE_M
    assert r["tcp_error_m"] == pytest.approx(r["distance"])


def test_a_tampered_exact_approach_is_refused(tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["train", "hebi-rrr", "--goal", *GOALS["hebi-rrr"], "--bins", "10", "-o", str(out)]) == 0
    with np.load(out) as z:
        q = z["approach_q"].copy()
    q[0, 1] += 0.05                                             # no longer an IK solution of the goal
    bad = edited_npz(out, tmp_path / "bad.npz", approach_q=q)
    capsys.readouterr()
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "damaged policy file" in err and "misses the goal" in err
    only = edited_npz(out, tmp_path / "only.npz", approach_branch=None)
    assert main(["run", str(only)]) == 2
    assert "approach_q with approach_branch" in capsys.readouterr().err


# ------------------------------------------------------------------ pick-place over every branch
@pytest.mark.parametrize("robot, pick, place", [
    ("hebi-rrr", ("0.30", "-0.12", "0.06"), ("0.10", "0.32", "0.10")),      # no grid state within 3 cm above it
    ("hebi-rrr", ("0.0358", "-0.0740", "0.2543"), ("0.10", "0.32", "0.10")),  # another branch's line hits the ground
    ("makeblock-rrp", ("0.15", "-0.06", "-0.10"), ("0.08", "0.12", "-0.07")),
])
def test_pick_place_the_issue_refused_succeeds_exactly(robot, pick, place, capsys):
    assert main(["pick-place", robot, "--pick", *pick, "--place", *place, "--backend", "sim", "--fast",
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["ok"] and r["planner"] == "table"
    stops = {st["name"]: st for st in r["stops"]}
    for name in ("grip", "release", "pre-grasp", "pre-place"):
        assert stops[name]["tcp_error"] <= IK_TOLERANCE_M        # the twin's stops are IK solutions
    assert r["pick_error_m"] < 0.002 and r["place_error_m"] < 0.002    # on the simulated arm, its TCP noise


# ------------------------------------------------------------------ the environments
def _make(env_id: str, **kw) -> Any:
    return gym.make(env_id, **kw)


@pytest.mark.parametrize("robot", ROBOTS)
def test_reach_accepts_the_default_goal_at_10_bins_and_ends_exactly(robot):
    coarse = _make("armtwin/Reach-v0", robot=robot, bins=10)           # refused before the approach states
    try:
        assert coarse.unwrapped.goal_mask.any()
    finally:
        coarse.close()
    env = _make("armtwin/Reach-v0", robot=robot, bins=10, exact=True)
    try:
        u = env.unwrapped
        assert u.approach is not None and np.array_equal(u.goal_mask, u.approach.mask)
        policy = shortest_path(*u.transition_arrays()).policy
        env.reset(seed=0, options={"solvable": True})
        info: dict = {}
        reward = 0.0
        for _ in range(200):
            _, reward, terminated, _, info = env.step(int(policy[u.state]))
            if terminated:
                break
        assert info["is_success"] and reward == 1.0
        assert info["exact_error_m"] <= IK_TOLERANCE_M
        assert np.linalg.norm(info["exact_tcp"] - u.goal) <= IK_TOLERANCE_M
        assert np.linalg.norm(info["tcp"] - u.goal) > info["exact_error_m"]     # the grid state is not the goal
    finally:
        env.close()


def test_pick_place_env_exact_steps_carry_both_points():
    env = _make("armtwin/PickPlace-v0", robot="hebi-rrr", bins=10, exact=True)
    try:
        u = env.unwrapped
        policy = shortest_path(*u.transition_arrays()).policy
        env.reset(seed=0, options={"solvable": True})
        exact = []
        info: dict = {}
        for _ in range(400):
            _, _, terminated, _, info = env.step(int(policy[u.state]))
            if "exact_tcp" in info:
                exact.append((info["phase"], info["exact_tcp"]))
            if terminated:
                break
        assert info["is_success"] and [p for p, _ in exact] == [1, 1]
        assert np.linalg.norm(exact[0][1] - u.pick) <= IK_TOLERANCE_M
        assert np.linalg.norm(exact[1][1] - u.place) <= IK_TOLERANCE_M
    finally:
        env.close()
