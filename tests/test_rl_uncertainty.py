"""Collision probabilities from the lengths' uncertainty, robust plans and chunked fills.

Pure math first (the draws, robust tables on arrays), then PyBullet in DIRECT mode, all in this
process (``client=None``); tests/test_rl_cluster.py runs the same fills on Dask clusters.
"""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.rl import Grid, Table, build_table, goal_states, outcomes
from armtwin.rl.fill_tasks import FillTask, assemble_slabs, run_fill, slab_rows, slab_tasks
from armtwin.rl.paths import plan_path
from armtwin.rl.uncertainty import (
    CollisionProbabilities,
    collision_probabilities,
    draw_lengths,
    robust_table,
    state_probabilities,
    uncertain_count,
)
from armtwin.urdf import LengthUncertainty, load_robot

NAMES = ("l1", "l2", "l3", "o1")

# a wall 3 mm beyond the stretched arm's TCP (q = 0) and a block the arm passes through deeply
WALL_AND_BLOCK = """name = "wall-and-block"
[[obstacle]]
name = "wall"
shape = "box"
size = [0.02, 0.3, 0.3]
position = [0.448, -0.0425, 0.086]
[[obstacle]]
name = "block"
shape = "box"
size = [0.12, 0.08, 0.12]
position = [0.25, 0.16, 0.086]
"""
SIGMA = 0.003


def _uncertain(robot="hebi-rrr", **std):
    return load_robot(robot, [f"uncertainty.std.{k}={v}" for k, v in std.items()])


# --------------------------------------------------------------------------- the draws (pure)
def test_draws_follow_the_covariance_and_the_seed():
    a = np.array([[2.0, 0.6, 0.0], [0.6, 1.0, -0.3], [0.0, -0.3, 1.5]]) * 1e-6
    cov = np.zeros((4, 4))
    cov[:3, :3] = a                                     # o1 exact
    ps = load_robot("hebi-rrr").with_uncertainty(LengthUncertainty(NAMES, cov))
    d = draw_lengths(ps, 10_000, seed=7)
    assert d.shape == (10_000, 4)
    np.testing.assert_array_equal(d[:, 3], ps.p[3])     # a length with std 0 keeps its value exactly
    np.testing.assert_allclose(d.mean(axis=0), ps.p, atol=4 * np.sqrt(2e-6 / 10_000))
    np.testing.assert_allclose(np.cov(d.T), cov, atol=0.05 * 2e-6)
    np.testing.assert_array_equal(draw_lengths(ps, 5, seed=7), d[:5])   # the first draws of the same seed
    assert not np.array_equal(draw_lengths(ps, 5, seed=8), d[:5])


def test_perfectly_correlated_lengths_draw_together():
    cov = np.zeros((4, 4))
    cov[1:3, 1:3] = np.array([[4.0, 2.0], [2.0, 1.0]]) * 1e-6      # l2 = 2 l3 (+ const): rank 1
    ps = load_robot("hebi-rrr").with_uncertainty(LengthUncertainty(NAMES, cov))
    d = draw_lengths(ps, 200, seed=0) - ps.p
    np.testing.assert_allclose(d[:, 1], 2 * d[:, 2], atol=1e-12)
    assert np.std(d[:, 1]) == pytest.approx(2e-3, rel=0.2)


@pytest.mark.parametrize("samples", [0, -1, 1.5, True, 10**6])
def test_bad_sample_counts_are_errors(samples):
    with pytest.raises(ArmtwinError, match="samples must be"):
        draw_lengths(_uncertain(l2=0.001), samples)


def test_a_set_without_uncertainty_is_an_error_saying_how_to_give_one():
    with pytest.raises(ArmtwinError, match=r"no \[uncertainty\].*uncertainty.std.l2"):
        draw_lengths(load_robot("hebi-rrr"), 4)


def test_uncertain_count():
    assert uncertain_count([0.0, 0.25, 1.0, 0.5, 0.0]) == 2


# --------------------------------------------------------------------------- robust tables (pure)
def _line_table(n=6):
    """Joint 1 a line of n states, joints 2 and 3 two bins each: a toy table, nothing collides."""
    grid = Grid([0, 0, 0], [1, 1, 1], [n, 2, 2])
    S = grid.n_states
    return Table(grid, grid.next_states(), np.zeros(S, bool), np.zeros((S, 6), bool), np.zeros((S, 3), np.float32))


def test_robust_table_fails_what_exceeds_the_threshold():
    table = _line_table()
    S = table.n_states
    state = np.zeros(S, np.float32)
    motion = np.zeros((S, 6), np.float32)
    state[8] = 0.25                                     # a state some sampled twins collide in
    motion[0, 1] = 0.5                                  # and a move
    probs = CollisionProbabilities(state, motion, 4, 0, np.zeros((4, 4)))
    strict = robust_table(table, probs, 0.0)
    assert strict.collides[8] and strict.collides.sum() == 1
    assert strict.motion_collides[0, 1] and strict.motion_collides.sum() == 1
    fail = strict.failure_mask()
    assert fail[0, 1] and fail[4, 1] and not fail[4, 0]     # 4 -> 8 enters the uncertain state
    loose = robust_table(table, probs, 0.25)                # only what exceeds 0.25
    assert not loose.collides.any() and loose.motion_collides[0, 1]
    assert not robust_table(table, probs, 1.0).failure_mask().any()
    with pytest.raises(ArmtwinError, match="probability 0..1"):
        robust_table(table, probs, 1.5)
    wrong = CollisionProbabilities(state[:4], motion[:4], 4, 0, np.zeros((4, 4)))
    with pytest.raises(ArmtwinError, match="do not fit"):
        robust_table(table, wrong, 0.0)


def test_robust_plan_on_arrays_goes_around_an_uncertain_state():
    """On a 6 x 3 x 2 grid the shortest way from one end to the other runs straight along joint 1;
    with the middle state of that line uncertain it steps aside."""
    grid = Grid([0, 0, 0], [1, 1, 1], [6, 3, 2])
    S = grid.n_states
    table = Table(grid, grid.next_states(), np.zeros(S, bool), np.zeros((S, 6), bool), np.zeros((S, 3), np.float32))
    start, goal = grid.encode([0, 0, 0]), grid.encode([5, 0, 0])
    mask = np.zeros(S, bool)
    mask[goal] = True
    from armtwin.rl import plan, rollout

    def path(t):
        out = outcomes(t, mask)
        res = plan("shortest", t.next_state, out)
        return rollout(res.policy, t.next_state, out, int(start), 50)

    nominal = path(table)
    middle = grid.encode([3, 0, 0])
    assert middle in nominal and len(nominal) == 6
    state = np.zeros(S, np.float32)
    state[middle] = 0.125
    robust = path(robust_table(table, CollisionProbabilities(state, np.zeros((S, 6), np.float32), 8, 0,
                                                             np.zeros((8, 4))), 0.0))
    assert middle not in robust and robust[-1] == goal and len(robust) == 8


# --------------------------------------------------------------------------- probabilities (PyBullet)
@pytest.fixture(scope="module")
def wall():
    from armtwin.twin import parse_scene

    return parse_scene(WALL_AND_BLOCK)


@pytest.fixture(scope="module")
def wall_grid():
    return Grid([-0.6, -0.3, -0.3], [0.6, 0.3, 0.3], [13, 7, 7])


def test_far_states_are_0_deep_ones_1_and_one_sigma_between(wall, wall_grid, make_twin):
    """Every point of the arm moves by at most the sum of the length changes, so a state whose
    clearance exceeds twice the largest such sum collides in no sampled twin and one that
    penetrates deeper collides in all; the stretched arm 1 sigma from the wall in some only."""
    ps = _uncertain(l2=SIGMA, l3=SIGMA)
    K, seed = 8, 0
    probs = collision_probabilities(ps, wall, wall_grid, K, seed=seed)
    assert probs.state.dtype == np.float32 and probs.motion.dtype == np.float32
    assert probs.state.shape == (wall_grid.n_states,) and probs.motion.shape == (wall_grid.n_states, 6)
    assert set(np.unique(probs.state * K)) <= set(range(K + 1))
    twin = make_twin(ps, wall)
    Q = wall_grid.q(np.arange(wall_grid.n_states))
    clearance = np.array([twin.clearance(q) for q in Q])
    bound = 2 * np.abs(draw_lengths(ps, K, seed) - ps.p).sum(axis=1).max() + 1e-3
    far, deep = clearance > bound, clearance < -bound
    assert far.sum() > 50 and deep.sum() > 10           # the scene has both
    assert np.all(probs.state[far] == 0) and np.all(probs.state[deep] == 1)
    # the stretched arm: its gripper face is 1 sigma from the wall
    s0 = int(wall_grid.nearest(np.zeros(3)))
    assert twin.clearance(Q[s0]) == pytest.approx(SIGMA, abs=1e-6)
    assert 0 < state_probabilities(ps, wall, Q[s0], 32, seed=1)[0] < 1
    # the grid's figure is the same draws' verdicts at that state
    assert probs.state[s0] == state_probabilities(ps, wall, Q[s0], K, seed=seed)[0]
    assert probs.uncertain()[s0] == (0 < probs.state[s0] < 1)


def test_sigma_zero_gives_the_nominal_table_k_times(wall, wall_grid, make_twin):
    ps = load_robot("hebi-rrr").with_uncertainty(LengthUncertainty.exact(NAMES))
    probs = collision_probabilities(ps, wall, wall_grid, 3, seed=5)
    np.testing.assert_array_equal(probs.lengths, np.tile(ps.p, (3, 1)))
    nominal = build_table(make_twin(ps, wall), wall_grid, cache_dir=False)
    np.testing.assert_array_equal(probs.state, nominal.collides.astype(np.float32))
    np.testing.assert_array_equal(probs.motion, nominal.motion_collides.astype(np.float32))


# --------------------------------------------------------------------------- robust plans (PyBullet)
def _ball_scene(dz: float):
    from armtwin.twin import parse_scene

    r = 0.02
    return parse_scene(f'name = "ball-near-path"\n[[obstacle]]\nname = "ball"\nshape = "sphere"\nradius = {r}\n'
                       f'position = [0.41, -0.0425, {0.209 + dz + r}]\n')


def _min_clearance(twin, path_q, per_step=8):
    """The twin's smallest clearance along a joint path, ``per_step`` samples per move."""
    t = np.linspace(0.0, 1.0, per_step + 1)[:-1, None]
    dense = np.concatenate([a + t * (b - a) for a, b in zip(path_q[:-1], path_q[1:])] + [path_q[-1:]])
    return min(twin.clearance(q) for q in dense)


def test_the_robust_plan_keeps_clear_of_an_obstacle_the_nominal_plan_grazes(make_twin):
    """hebi-rrr turns joint 1 from -1.2 to 1.2 rad under a ball 4 mm above its gripper's sweep;
    with l2 and l3 known to 7 mm the nominal shortest path passes the ball within 2 sigma (a
    move some sampled twins touch it on), the robust one (nothing that collides in any of 8
    sampled twins) keeps farther from everything. (The motion proof refuses only moves that
    touch: a margin against an uncertain arm is the sampled twins' to give.)"""
    sigma = 0.007
    ps = _uncertain(l2=sigma, l3=sigma)
    scene = _ball_scene(0.004)
    grid = Grid.for_robot(ps, 21)
    start, goal = np.array([-1.2, 0.5, -0.5]), ps.tcp(np.array([1.2, 0.5, -0.5]))
    twin = make_twin(ps, scene)
    table = build_table(twin, grid, cache_dir=False)
    probs = collision_probabilities(ps, scene, grid, 8, seed=0)
    paths = {}
    for name, t in (("nominal", table), ("robust", robust_table(table, probs, 0.0))):
        paths[name] = plan_path(t, goal_states(t, goal, 0.03), start)
    twin = make_twin(ps, scene)
    nominal = _min_clearance(twin, grid.q(paths["nominal"]))
    robust = _min_clearance(twin, grid.q(paths["robust"]))
    assert 0 < nominal < 2 * sigma
    assert robust > nominal + 0.005
    # the nominal path's moves are uncertain, the robust path's are not
    moves = lambda p: [(a, next(k for k in range(6) if table.next_state[a, k] == b)) for a, b in zip(p[:-1], p[1:])]  # noqa: E731
    assert max(probs.motion[a, k] for a, k in moves(paths["nominal"])) > 0
    assert max(probs.motion[a, k] for a, k in moves(paths["robust"])) == 0


# --------------------------------------------------------------------------- chunked fills (PyBullet)
def test_slab_rows_cover_the_grid():
    for b1 in (2, 3, 7, 24, 200):
        for chunks in (1, 2, 5, 64, 1000):
            rows = slab_rows(b1, chunks)
            assert rows[0][0] == 0 and rows[-1][1] == b1
            assert all(a < b for a, b in rows) and all(rows[i][1] == rows[i + 1][0] for i in range(len(rows) - 1))


@pytest.mark.parametrize("robot, bins, chunks", [("hebi-rrr", (11, 6, 7), 4), ("hebi-rrr", (5, 6, 7), 4),
                                                 ("makeblock-rrp", (9, 7, 5), 3), ("makeblock-rrp", (16, 12, 8), 3)])
def test_a_fill_in_slabs_equals_the_whole_fill(robot, bins, chunks, make_twin):
    from armtwin.twin import load_scene

    ps = load_robot(robot)
    scene = load_scene("default", family=ps.family.name)
    grid = Grid.for_robot(ps, bins)
    twin = make_twin(ps, scene)
    whole = build_table(twin, grid, cache_dir=False)
    tasks = slab_tasks(twin.spec(), grid, chunks)
    assert len(tasks) == min(chunks, bins[0] - 1)
    results = {t.index: run_fill(t) for t in tasks}
    for t in tasks:         # every slab samples its moves as the whole grid does
        part = build_table(twin, t.grid, cache_dir=False, workers=1)
        assert part.meta["motion_samples"] == whole.meta["motion_samples"]
        assert part.meta.get("motion_margins") == whole.meta.get("motion_margins")
    collides, motion_up, meta = assemble_slabs(grid, tasks, results)
    assert whole.motion_up is not None and whole.collides.any() and whole.motion_up.any()
    np.testing.assert_array_equal(collides, whole.collides)
    np.testing.assert_array_equal(motion_up, whole.motion_up)
    assert meta["slabs"] == len(tasks) and meta["motion_samples"] == whole.meta["motion_samples"]
    assert meta["motion_refused"] == whole.meta["motion_refused"] and "motion_refused_rows" not in meta


def test_a_fill_task_ships_bits(wall, wall_grid):
    ps = load_robot("hebi-rrr")
    from armtwin.twin.pool import TwinSpec

    res = run_fill(FillTask(TwinSpec(ps.to_toml(), ps.urdf(), wall), wall_grid, 3))
    S = wall_grid.n_states
    assert res.index == 3 and res.nbytes == (S + 7) // 8 + (3 * S + 7) // 8      # half a byte per state
    with TwinSpec(ps.to_toml(), ps.urdf(), wall).build() as twin:
        whole = build_table(twin, wall_grid, cache_dir=False)
    np.testing.assert_array_equal(res.collides(), whole.collides)
    np.testing.assert_array_equal(res.motion_collides(wall_grid), whole.motion_collides)
