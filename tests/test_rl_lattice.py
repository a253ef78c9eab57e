"""The lattice search without PyBullet: synthetic obstacle fields in joint space and a toy planar
arm in a voxel workspace (optimality against Dijkstra, determinism, laziness, limits, exact ends,
the workspace heuristic's bound)."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
import zlib

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from armtwin.errors import ArmtwinError
from armtwin.rl.grid import Grid
from armtwin.rl.lattice import (JointGoals, Lattice, LazyChecks, TcpGoal, exact_approach, path_length, plan_lattice,
                                shortcut)
from armtwin.rl.lattice_heuristics import VoxelField, joint_heuristic, workspace_heuristic


class Field:
    """A random obstacle field on a lattice: blocked grid states, and blocked segments decided by a
    hash of their (rounded, unordered) ends — the same verdicts whatever asks."""

    def __init__(self, lattice: Lattice, seed: int, p_state: float, p_move: float):
        self.L = lattice
        rng = np.random.default_rng(seed)
        self.blocked = rng.random(lattice.n_states) < p_state
        self.p_move, self.seed = p_move, seed
        self.state_calls: list[tuple] = []
        self.move_calls: list[tuple] = []

    def index_of(self, q):
        t = (np.asarray(q) - self.L.lower) / self.L.step_size
        r = np.rint(t)
        if np.all(np.abs(t - r) < 1e-9):
            return self.L.encode(tuple(int(v) for v in r))
        return None

    def state_free(self, q) -> bool:
        self.state_calls.append(tuple(np.round(q, 9)))
        s = self.index_of(q)
        return True if s is None else not bool(self.blocked[s])

    def move_free(self, a, b) -> bool:
        if np.array_equal(a, b):           # no motion (the search never asks)
            return True
        key = tuple(sorted([tuple(np.round(a, 9)), tuple(np.round(b, 9))]))
        self.move_calls.append(key)
        return zlib.crc32(repr((self.seed, key)).encode()) % 1000 >= 1000 * self.p_move


def reference_cost(L: Lattice, field: Field, start, goal) -> float:
    """Dijkstra over the whole lattice with every check made eagerly (scipy): grid moves, the
    start's segments to its cell's corners, the goal's from its cell's corners, and the straight
    segment between the two when they share a cell."""
    S = L.n_states
    START, GOAL = S, S + 1
    rows, cols, w = [], [], []
    Q = {s: L.q(s) for s in range(S)}
    free = {s: field.state_free(Q[s]) for s in range(S)}
    for s in range(S):
        if not free[s]:
            continue
        idx = L.decode(s)
        for j in range(L.n):
            if idx[j] + 1 < L.shape[j]:
                t = s + L.strides[j]
                if free[t] and field.move_free(Q[s], Q[t]):
                    rows += [s, t]
                    cols += [t, s]
                    w += [L.step_size[j]] * 2
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    for c in L.corners(start):
        if free[c] and field.move_free(start, Q[c]):
            rows.append(START)
            cols.append(c)
            w.append(max(np.abs(start - Q[c]).sum(), 1e-15))
    for c in L.corners(goal):
        if free[c] and field.move_free(Q[c], goal):
            rows.append(c)
            cols.append(GOAL)
            w.append(max(np.abs(goal - Q[c]).sum(), 1e-15))
    if np.all(np.abs(start - goal) < L.step_size) and field.move_free(start, goal):   # one cell: straight there
        rows.append(START)
        cols.append(GOAL)
        w.append(max(np.abs(goal - start).sum(), 1e-15))
    G = coo_matrix((w, (rows, cols)), shape=(S + 2, S + 2)).tocsr()
    return float(dijkstra(G, indices=START)[GOAL])


def random_point(L: Lattice, field: Field, rng, on_grid: bool):
    """A random free joint state, a grid point or anywhere."""
    while True:
        q = L.q_of_index([int(rng.integers(0, b)) for b in L.shape]) if on_grid else rng.uniform(L.lower, L.upper)
        if field.state_free(q):
            return q


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shape=st.sampled_from([(9, 9), (5, 6, 4), (4, 3, 4, 3)]),
       p_state=st.floats(0.0, 0.35), p_move=st.floats(0.0, 0.25), on_grid=st.booleans(),
       heuristic=st.sampled_from(["joint", "zero"]))
def test_epsilon_one_is_optimal_like_dijkstra(seed, shape, p_state, p_move, on_grid, heuristic):
    L = Lattice(-np.ones(len(shape)), np.linspace(1.0, 2.0, len(shape)), shape)
    rng = np.random.default_rng(seed)
    field = Field(L, seed, p_state, p_move)
    start, goal = random_point(L, field, rng, on_grid), random_point(L, field, rng, on_grid)
    best = reference_cost(L, field, start, goal)
    h = (lambda Q: np.zeros(len(Q))) if heuristic == "zero" else None
    if not np.isfinite(best):
        with pytest.raises(ArmtwinError, match="no collision-free path on the lattice"):
            plan_lattice(L, start, [goal], field.state_free, field.move_free, epsilon=1.0, heuristic=h)
        return
    res = plan_lattice(L, start, [goal], field.state_free, field.move_free, epsilon=1.0, heuristic=h)
    assert res.cost == pytest.approx(best, abs=1e-9)
    # the path is what it says: exact ends, one-bin moves between grid states, every check free
    assert np.array_equal(res.q[0], start) and np.array_equal(res.q[-1], goal)
    assert path_length(res.q, ord=1) == pytest.approx(res.cost, abs=1e-9)
    inner = L.q_of_index(np.array([L.decode(s) for s in res.states]).reshape(-1, L.n))
    steps = np.abs(np.diff(inner, axis=0)) / L.step_size
    assert np.all(np.isclose(steps.sum(axis=1), 1.0)) and np.all(np.isclose(steps.max(axis=1), 1.0))
    assert all(field.state_free(q) for q in res.q)
    assert all(field.move_free(a, b) for a, b in zip(res.q[:-1], res.q[1:]) if not np.array_equal(a, b))
    # weighted A* stays within epsilon of the optimum (the joint heuristic is consistent)
    loose = plan_lattice(L, start, [goal], field.state_free, field.move_free, epsilon=2.5)
    assert best - 1e-9 <= loose.cost <= 2.5 * best + 1e-9


def test_the_same_inputs_give_the_same_path_in_any_process():
    code = ("import numpy as np\n"
            "from armtwin.rl.lattice import Lattice, plan_lattice\n"
            "L = Lattice([0, 0, 0], [1, 1, 1], 11)\n"
            "free = lambda q: not (0.3 < q[0] < 0.7 and q[2] < 0.8)\n"
            "r = plan_lattice(L, [0.05, 0.5, 0.1], [[0.95, 0.5, 0.1]], free, lambda a, b: True, epsilon=2.0)\n"
            "print(repr(r.q.tolist()), r.stats.expanded)\n")
    outs = []
    for hash_seed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=hash_seed)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
        assert out.returncode == 0, out.stderr
        outs.append(out.stdout)
    assert outs[0] == outs[1]
    # ties (this grid has many equal-cost paths around the wall) are broken the same way in-process too
    L = Lattice([0, 0, 0], [1, 1, 1], 11)
    free = lambda q: not (0.3 < q[0] < 0.7 and q[2] < 0.8)  # noqa: E731
    a = plan_lattice(L, [0.05, 0.5, 0.1], [[0.95, 0.5, 0.1]], free, lambda a, b: True, epsilon=2.0)
    assert outs[0].strip() == f"{a.q.tolist()!r} {a.stats.expanded}"


def test_checks_are_lazy_and_cached():
    L = Lattice(np.zeros(4), np.ones(4), 7)
    field = Field(L, 3, 0.25, 0.15)
    checks = LazyChecks(field.state_free, field.move_free)
    res = plan_lattice(L, np.full(4, 0.02), [np.full(4, 0.97)], checks=checks, epsilon=1.5)
    st_ = res.stats
    # every callable call is a distinct question, and the counters count the calls
    assert len(field.state_calls) == len(set(field.state_calls)) == checks.state_checks == st_.state_checks
    assert len(field.move_calls) == len(set(field.move_calls)) == checks.move_checks == st_.move_checks
    # a move is checked only after its end state passed (the one the search would enter)
    checked_free = {c for c in list(field.state_calls)
                    if (s := field.index_of(np.array(c))) is None or not field.blocked[s]}
    for a, b in field.move_calls:
        assert a in checked_free or b in checked_free
    # far fewer checks than an eager search, which checks all 2n successors of every expanded state
    assert st_.move_checks < 0.4 * 2 * L.n * st_.expanded
    assert st_.state_checks < 0.4 * 2 * L.n * st_.expanded + 2
    assert st_.generated > st_.state_checks
    # a second search in the same field asks nothing it asked before
    before = (checks.state_checks, checks.move_checks)
    again = plan_lattice(L, np.full(4, 0.02), [np.full(4, 0.97)], checks=checks, epsilon=1.5)
    assert np.array_equal(again.q, res.q) and (checks.state_checks, checks.move_checks) == before


def test_in_free_space_each_expanded_state_costs_one_state_and_one_move_check():
    L = Lattice(np.zeros(6), np.ones(6), 9)
    calls = {"state": 0, "move": 0}

    def state_free(q):
        calls["state"] += 1
        return True

    def move_free(a, b):
        calls["move"] += 1
        return True

    res = plan_lattice(L, np.full(6, 0.1), [np.full(6, 0.9)], state_free, move_free, epsilon=1.0)
    # start and goal states, plus one per expanded state; one move into each expanded state and the goal
    assert calls["state"] == res.stats.expanded + 2
    assert calls["move"] == res.stats.expanded + 1
    assert res.cost == pytest.approx(np.abs(np.full(6, 0.8)).sum())


def test_max_expansions_and_timeout_say_how_far_the_search_got():
    L = Lattice(np.zeros(5), np.ones(5), 12)
    wall = lambda q: not (0.4 < q[0] < 0.6 and q[1] < 0.95)  # noqa: E731  a 5-D wall with a thin gap
    with pytest.raises(ArmtwinError, match=r"stopped at max_expansions=50 .*50 states expanded, [\d,]+ generated"):
        plan_lattice(L, np.full(5, 0.05), [[0.95, 0.05, 0.5, 0.5, 0.5]], wall, lambda a, b: True, max_expansions=50)

    def slow(q):
        time.sleep(0.002)
        return wall(q)

    t0 = time.perf_counter()
    with pytest.raises(ArmtwinError, match=r"stopped at the timeout of 0\.1 s .* states expanded, .*nearest the goal"):
        plan_lattice(L, np.full(5, 0.05), [[0.95, 0.05, 0.5, 0.5, 0.5]], slow, lambda a, b: True, timeout=0.1)
    assert time.perf_counter() - t0 < 2.0
    seen = []
    with pytest.raises(ArmtwinError):
        plan_lattice(L, np.full(5, 0.05), [[0.95, 0.05, 0.5, 0.5, 0.5]], wall, lambda a, b: True, max_expansions=250,
                     progress=seen.append, progress_every=100)
    assert [s.expanded for s in seen] == [100, 200]
    assert seen[1].generated > seen[0].generated > 0 and seen[1].seconds >= seen[0].seconds


def test_enclosed_goals_and_bad_inputs_are_one_line_errors():
    L = Lattice(np.zeros(2), np.ones(2), 9)
    ring = lambda q: not (0.1 < max(abs(q[0] - 0.75), abs(q[1] - 0.75)) < 0.2)  # noqa: E731  around the goal
    with pytest.raises(ArmtwinError, match="no collision-free path on the lattice .*every state reachable"):
        plan_lattice(L, [0.0, 0.0], [[0.75, 0.75]], ring, lambda a, b: True)
    ok = lambda q: True  # noqa: E731
    go = lambda a, b: True  # noqa: E731
    with pytest.raises(ArmtwinError, match="the start .* collides"):
        plan_lattice(L, [0.5, 0.5], [[0.1, 0.1]], lambda q: q[0] != 0.5, go)
    with pytest.raises(ArmtwinError, match="epsilon must be a finite number >= 1"):
        plan_lattice(L, [0.5, 0.5], [[0.1, 0.1]], ok, go, epsilon=0.5)
    with pytest.raises(ArmtwinError, match=r"goal 1: joint 2 = 1\.5 is outside the lattice's range"):
        plan_lattice(L, [0.5, 0.5], [[0.1, 1.5]], ok, go)
    with pytest.raises(ArmtwinError, match=r"joint goals must be a \(k, 2\) array"):
        plan_lattice(L, [0.5, 0.5], [[0.1, 0.1, 0.1]], ok, go)
    with pytest.raises(ArmtwinError, match="bins must be whole numbers >= 2"):
        Lattice([0, 0], [1, 1], [3, 1])
    with pytest.raises(ArmtwinError, match="heuristic must return 1 numbers >= 0"):
        plan_lattice(L, [0.0, 0.0], [[0.75, 0.75]], ok, go, heuristic=lambda Q: -np.ones(len(Q)))


def test_lattice_states_and_values_are_the_grids():
    grid = Grid([-2.0, -0.5, -2.5], [2.0, 1.8, 2.5], [7, 5, 6])
    L = Lattice.of(grid)
    S = np.arange(grid.n_states)
    assert L.n_states == grid.n_states
    for s in S[::7]:
        assert np.array_equal(L.q(int(s)), grid.q(s))
        assert L.encode(L.decode(int(s))) == s == int(grid.encode(grid.decode(s)))
    q = np.array([0.1, 0.2, 0.3])
    assert L.nearest(q) == grid.nearest(q)
    assert len(L.corners(q)) == 8 and set(L.corners(grid.q(5))) == {5}
    inside = L.corners(q)
    assert all(np.all(np.abs(L.q(c) - q) < L.step_size) for c in inside)


def test_shortcut_keeps_the_ends_and_only_free_segments():
    L = Lattice([0, 0], [1, 1], 21)
    free = lambda q: not (0.3 < q[0] < 0.7 and q[1] < 0.8)  # noqa: E731

    def move_free(a, b):
        return all(free(a + t * (b - a)) for t in np.linspace(0, 1, 101))

    res = plan_lattice(L, [0.1, 0.1], [[0.9, 0.12]], free, move_free, epsilon=1.0)
    short = shortcut(res.q, move_free)
    assert np.array_equal(short[0], res.q[0]) and np.array_equal(short[-1], res.q[-1])
    assert len(short) < len(res.q) and path_length(short) < path_length(res.q)
    assert all(move_free(a, b) for a, b in zip(short[:-1], short[1:]))


# ------------------------------------------------------------------------------ a toy planar arm
LINKS = (0.3, 0.25)
RES = 0.025
WALL = (0.05, 0.35, 0.07, 0.13)        # x0, x1, y0, y1: a wall in front of the arm (m)


def toy_tcp(Q):
    Q = np.asarray(Q, dtype=float)
    a, b = Q[..., 0], Q[..., 0] + Q[..., 1]
    x = LINKS[0] * np.cos(a) + LINKS[1] * np.cos(b)
    y = LINKS[0] * np.sin(a) + LINKS[1] * np.sin(b)
    return np.stack([x, y, np.full_like(x, 0.5 * RES)], axis=-1)


def toy_points(Q):
    """(k, 50, 2): points along both links of each joint state of ``Q`` (k, 2)."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    t = np.linspace(0.0, 1.0, 25)[None, :, None]
    elbow = LINKS[0] * np.stack([np.cos(Q[:, 0]), np.sin(Q[:, 0])], axis=-1)[:, None, :]
    tip = toy_tcp(Q)[:, None, :2]
    return np.concatenate([t * elbow, elbow + t * (tip - elbow)], axis=1)


def in_wall(P):
    return (P[..., 0] > WALL[0]) & (P[..., 0] < WALL[1]) & (P[..., 1] > WALL[2]) & (P[..., 1] < WALL[3])


def toy_state_free(q) -> bool:
    return not in_wall(toy_points(q)).any()


def toy_move_free(a, b) -> bool:
    t = np.linspace(0, 1, 9)[:, None]
    return not in_wall(toy_points(a + t * (b - a))).any()


def toy_field(target, radius):
    """Conservative occupancy: a voxel is occupied when it lies wholly in the wall."""
    origin = np.array([-0.6, -0.6, 0.0])
    n = int(round(1.2 / RES))
    lo = origin[:2] + np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1) * RES
    occ = ((lo[..., 0] >= WALL[0]) & (lo[..., 0] + RES <= WALL[1]) & (lo[..., 1] >= WALL[2])
           & (lo[..., 1] + RES <= WALL[3]))
    return VoxelField(occ[..., None], origin, RES, target, radius)


def test_workspace_heuristic_is_a_lower_bound_and_saves_expansions():
    L = Lattice([-np.pi, -2.6], [np.pi, 2.6], [41, 33])
    target, radius = np.array([0.3, 0.25, 0.5 * RES]), 0.03
    field = toy_field(target, radius)
    assert field.occupied.any()                      # the wall is in the grid
    h = workspace_heuristic(toy_tcp, field, rates=[sum(LINKS), LINKS[1]])
    # the true cost to go from every state: Dijkstra from the goal states over the eagerly checked grid
    S = L.n_states
    Q = L.q_of_index(np.array(list(itertools.product(*[range(b) for b in L.shape]))))
    free = np.array([toy_state_free(q) for q in Q])
    goal = free & (np.linalg.norm(toy_tcp(Q) - target, axis=1) <= radius)
    rows, cols, w = [], [], []
    for s in np.flatnonzero(free):
        idx = L.decode(int(s))
        for j in range(2):
            t = int(s) + L.strides[j]
            if idx[j] + 1 < L.shape[j] and free[t] and toy_move_free(Q[s], Q[t]):
                rows += [s, t]
                cols += [t, s]
                w += [L.step_size[j]] * 2
    sink = S                                 # every goal state joins a sink at no cost
    rows += list(np.flatnonzero(goal))
    cols += [sink] * int(goal.sum())
    w += [1e-15] * int(goal.sum())
    G = coo_matrix((w, (rows, cols)), shape=(S + 1, S + 1)).tocsr()
    to_go = dijkstra(G.T, indices=sink)[:S]
    hv = h(Q)
    reach = np.isfinite(to_go) & free
    assert reach.sum() > 100 and np.all(hv[reach] <= to_go[reach] + 1e-9)

    start = np.array([2.2, -0.3])
    region = lambda q: bool(np.linalg.norm(toy_tcp(q) - target) <= radius)  # noqa: E731
    blind = plan_lattice(L, start, region, toy_state_free, toy_move_free, heuristic=lambda Q: np.zeros(len(Q)),
                         epsilon=1.0)
    sighted = plan_lattice(L, start, region, toy_state_free, toy_move_free, heuristic=h, epsilon=1.0)
    assert sighted.cost == pytest.approx(blind.cost)
    assert sighted.stats.expanded < 0.7 * blind.stats.expanded


def test_the_voxel_distance_goes_round_a_wall():
    """Behind a wall the breadth-first bound exceeds the straight distance, and stays below the
    length of the shortest way round (over a wall end)."""
    r = 0.02
    occ = np.zeros((50, 50, 1), dtype=bool)
    occ[10:40, 24:26, 0] = True                                # a wall from x = 0.2 to 0.8 at y = 0.48..0.52
    goal = np.array([0.5, 0.7, 0.01])
    field = VoxelField(occ, [0.0, 0.0, 0.0], r, goal)
    below = np.array([[0.5, 0.3, 0.01], [0.3, 0.4, 0.01]])
    straight = np.linalg.norm(below - goal, axis=1)
    round_the_end = (np.linalg.norm(below - [0.8, 0.5, 0.01], axis=1) + np.linalg.norm(goal - [0.8, 0.5, 0.01]))
    lb = field.lower_bound(below)
    assert np.all(lb > straight + 0.05) and np.all(lb <= round_the_end)
    assert field.lower_bound(goal[None])[0] == 0.0
    # a voxel sealed off from the goal cannot reach it (conservative occupancy)
    occ[0:3, 0:3, 0] = True
    occ[0:2, 0:2, 0] = False
    sealed = VoxelField(occ, [0.0, 0.0, 0.0], r, goal)
    assert sealed.lower_bound([[0.01, 0.01, 0.01]])[0] == np.inf
    assert VoxelField(occ, [0.0, 0.0, 0.0], r, goal, conservative=False).lower_bound([[0.01, 0.01, 0.01]])[0] < 1.0


def test_tcp_goal_snaps_to_an_exact_solution():
    L = Lattice([-np.pi, -2.6], [np.pi, 2.6], [25, 21])
    target = np.array([0.3, 0.25, 0.5 * RES])

    def solve(q_seed):                       # closed-form IK of the toy arm, the branch of the seed's elbow
        x, y = target[:2]
        c = (x * x + y * y - LINKS[0] ** 2 - LINKS[1] ** 2) / (2 * LINKS[0] * LINKS[1])
        q2 = np.arccos(np.clip(c, -1, 1)) * (1 if q_seed[1] >= 0 else -1)
        q1 = np.arctan2(y, x) - np.arctan2(LINKS[1] * np.sin(q2), LINKS[0] + LINKS[1] * np.cos(q2))
        return np.array([q1, q2])

    field = toy_field(target, 0.0)
    h = workspace_heuristic(toy_tcp, field, rates=[sum(LINKS), LINKS[1]], inflation=3.0)
    goal = TcpGoal(target, toy_tcp, solve, radius=0.08)
    res = plan_lattice(L, [2.2, -0.3], goal, toy_state_free, toy_move_free, heuristic=h)
    assert np.linalg.norm(toy_tcp(res.q[-1]) - target) < 1e-12
    assert np.linalg.norm(toy_tcp(res.q[-2]) - target) <= 0.08
    assert all(toy_move_free(a, b) for a, b in zip(res.q[:-1], res.q[1:]))
    assert res.goal == -1 and res.stats.nearest == 0.0


def test_joint_heuristic_takes_the_nearest_goal():
    h = joint_heuristic([[0.0, 0.0], [1.0, 1.0]], weights=[1.0, 2.0])
    assert np.allclose(h(np.array([[0.9, 0.8], [0.1, 0.0]])), [0.1 + 0.4, 0.1])
    L = Lattice([0, 0], [1, 1], 11)
    res = plan_lattice(L, [0.85, 0.9], JointGoals(np.array([[0.0, 0.0], [1.0, 1.0]])), lambda q: True,
                       lambda a, b: True)
    assert res.goal == 1 and np.array_equal(res.q[-1], [1.0, 1.0])


def test_exact_approach_picks_the_first_goal_a_free_segment_joins():
    L = Lattice([0, 0], [1, 1], 11)                     # step 0.1
    goals = np.array([[0.55, 0.55], [0.22, 0.33], [0.83, 0.17]])
    wall = lambda q: not (0.5 <= q[0] <= 0.6 and 0.5 <= q[1] <= 0.6 and not np.allclose(q, goals[0]))  # noqa: E731

    def seg(a, b):
        return all(wall(a + t * (b - a)) for t in np.linspace(0, 1, 21)[1:-1])

    s, k = exact_approach(L, goals, wall, seg)
    assert k == 1 and s == L.nearest(goals[1])          # goal 0 is walled in; goal 1's nearest corner
    s, k = exact_approach(L, goals, wall, seg, usable=lambda c: c != L.nearest(goals[1]))
    assert k == 1 and s != L.nearest(goals[1]) and np.all(np.abs(L.q(s) - goals[1]) < L.step_size)
    with pytest.raises(ArmtwinError, match=r"no grid state next to the 1 free goal states .* segments blocked"):
        exact_approach(L, goals[:1], wall, seg)
    with pytest.raises(ArmtwinError, match="none of the 1 goal states is collision-free"):
        exact_approach(L, goals[:1], lambda q: False, seg)
