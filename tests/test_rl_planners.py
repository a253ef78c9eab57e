"""Pure-numpy tests of the grid, outcomes and planners (no PyBullet)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from armtwin.rl.grid import Grid
from armtwin.rl.planners import (FAILURE, NEUTRAL, SUCCESS, evaluate_policy, plan, policy_iteration,
                                 rollout, shortest_path, value_iteration)
from armtwin.rl.transitions import Table, goal_states, outcomes
from armtwin.errors import ArmtwinError


def bellman_q(next_state, outcome, V, rewards, gamma):
    """Reference Q, written loop-wise to be independent of the planners' vectorised code."""
    S, A = next_state.shape
    Q = np.empty((S, A))
    rs, rf, rn = rewards
    for s in range(S):
        for a in range(A):
            o = outcome[s, a]
            r = rs if o == SUCCESS else rf if o == FAILURE else rn
            Q[s, a] = r + (gamma * V[next_state[s, a]] if o == NEUTRAL else 0.0)
    return Q


def random_grid_table(seed, bins, p_collide, p_motion):
    rng = np.random.default_rng(seed)
    grid = Grid(-np.ones(3), np.ones(3), bins)
    S = grid.n_states
    collides = rng.random(S) < p_collide
    motion = rng.random((S, 6)) < p_motion
    tcp = rng.uniform(-1, 1, (S, 3)).astype(np.float32)
    table = Table(grid, grid.next_states(), collides, motion, tcp)
    free = np.flatnonzero(~collides)
    goal = np.zeros(S, dtype=bool)
    if free.size:
        goal[rng.choice(free, size=min(free.size, rng.integers(1, 4)), replace=False)] = True
    return table, goal


def assert_optimal(result, next_state, outcome, rewards, gamma):
    Q = bellman_q(next_state, outcome, result.value, rewards, gamma)
    # the values are the fixed point of the Bellman optimality equation ...
    np.testing.assert_allclose(Q.max(axis=1), result.value, atol=1e-9, rtol=0)
    # ... and the policy's actions attain it
    chosen = Q[np.arange(len(result.policy)), result.policy.astype(int)]
    np.testing.assert_allclose(chosen, result.value, atol=1e-9, rtol=0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), bins=st.tuples(*[st.integers(2, 6)] * 3),
       p_collide=st.floats(0.0, 0.5), p_motion=st.floats(0.0, 0.3), gamma=st.floats(0.5, 0.99))
def test_three_planners_agree_on_random_grids(seed, bins, p_collide, p_motion, gamma):
    table, goal = random_grid_table(seed, bins, p_collide, p_motion)
    if not goal.any():
        return
    out = outcomes(table, goal)
    rewards = (1.0, -1.0, 0.0)
    results = [value_iteration(table.next_state, out, gamma=gamma, tol=1e-13),
               policy_iteration(table.next_state, out, gamma=gamma),
               policy_iteration(table.next_state, out, gamma=gamma, init_policy="zeros"),
               shortest_path(table.next_state, out, gamma=gamma)]
    for r in results:
        assert_optimal(r, table.next_state, out, rewards, gamma)
        np.testing.assert_allclose(r.value, results[-1].value, atol=1e-9, rtol=0)
        # breadth-first layers start at the success edges; a goal that no free move enters has none
        assert r.iterations >= (0 if r.planner == "shortest" and not (out == SUCCESS).any() else 1)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), S=st.integers(1, 60), A=st.integers(1, 5),
       gamma=st.floats(0.3, 0.98))
def test_planners_agree_on_random_graphs(seed, S, A, gamma):
    """Arbitrary (non-grid, non-symmetric) deterministic tables use the reverse-CSR path."""
    rng = np.random.default_rng(seed)
    next_state = rng.integers(0, S, (S, A)).astype(np.int32)
    outcome = rng.choice([FAILURE, NEUTRAL, NEUTRAL, NEUTRAL, SUCCESS], size=(S, A)).astype(np.int8)
    res = [value_iteration(next_state, outcome, gamma=gamma, tol=1e-13),
           policy_iteration(next_state, outcome, gamma=gamma, init_policy="zeros"),
           shortest_path(next_state, outcome, gamma=gamma)]
    for r in res:
        assert_optimal(r, next_state, outcome, (1.0, -1.0, 0.0), gamma)
        np.testing.assert_allclose(r.value, res[-1].value, atol=1e-9, rtol=0)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), rn=st.floats(-0.2, 0.2), rf=st.floats(-5, 1), rs=st.floats(-1, 5))
def test_value_and_policy_iteration_agree_with_other_rewards(seed, rn, rf, rs):
    table, goal = random_grid_table(seed, (4, 3, 5), 0.2, 0.1)
    if not goal.any():
        return
    out = outcomes(table, goal)
    rewards = (rs, rf, rn)
    vi = value_iteration(table.next_state, out, rewards=rewards, gamma=0.9, tol=1e-13)
    pi = policy_iteration(table.next_state, out, rewards=rewards, gamma=0.9)
    for r in (vi, pi):
        assert_optimal(r, table.next_state, out, rewards, 0.9)
    np.testing.assert_allclose(vi.value, pi.value, atol=1e-9, rtol=0)


def dense_value_iteration(next_state, outcome, rewards, gamma, tol, max_iter=100_000):
    """Textbook synchronous value iteration: every state backed up in every sweep."""
    rs, rf, rn = rewards
    r = np.where(outcome == SUCCESS, rs, np.where(outcome == FAILURE, rf, rn))
    V = np.zeros(next_state.shape[0])
    sweeps = 0
    while True:
        newV = (r + gamma * np.where(outcome == NEUTRAL, V[next_state], 0.0)).max(axis=1)
        delta = np.abs(newV - V).max()
        V, sweeps = newV, sweeps + 1
        if delta <= tol or sweeps >= max_iter:
            return V, sweeps


def one_way_grid_table(seed, bins, p_collide, p_motion, p_stay):
    """A grid table whose moves are one-way here and there (some moves replaced by stays): still
    'every action stays or shifts the index by a constant', but not symmetric."""
    table, goal = random_grid_table(seed, bins, p_collide, p_motion)
    rng = np.random.default_rng(seed + 1)
    ns = table.next_state.copy()
    own = np.arange(ns.shape[0])[:, None]
    ns = np.where(rng.random(ns.shape) < p_stay, own, ns).astype(np.int32)
    return Table(table.grid, ns, table.collides, table.motion_collides, table.tcp), goal


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), bins=st.tuples(*[st.integers(2, 6)] * 3),
       p_collide=st.floats(0.0, 0.5), p_motion=st.floats(0.0, 0.3), p_stay=st.floats(0.0, 0.4),
       rewards=st.tuples(st.floats(-1, 5), st.floats(-5, 1), st.floats(-0.2, 0.2)),
       gamma=st.floats(0.3, 0.99), tol=st.sampled_from([1e-13, 1e-6, 1e-2]))
def test_value_iteration_iterates_are_those_of_textbook_sweeps(seed, bins, p_collide, p_motion, p_stay,
                                                                rewards, gamma, tol):
    """The sparse sweeps give exactly the values and sweep count of full synchronous sweeps, on
    symmetric and one-way grid tables, with any rewards and tolerances."""
    table, goal = one_way_grid_table(seed, bins, p_collide, p_motion, p_stay)
    if not goal.any():
        return
    out = outcomes(table, goal)
    ref, sweeps = dense_value_iteration(table.next_state, out, rewards, gamma, tol)
    res = value_iteration(table.next_state, out, rewards=rewards, gamma=gamma, tol=tol)
    np.testing.assert_array_equal(res.value, ref)
    assert res.iterations == sweeps
    # the greedy policy: the lowest action attaining the max of the Q values
    Q = bellman_q(table.next_state, out, res.value, rewards, gamma)
    np.testing.assert_array_equal(res.policy, np.argmax(Q, axis=1))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), S=st.integers(1, 60), A=st.integers(1, 12),
       rewards=st.tuples(st.floats(-1, 5), st.floats(-5, 1), st.floats(-0.2, 0.2)), gamma=st.floats(0.3, 0.98))
def test_value_iteration_iterates_on_random_graphs(seed, S, A, rewards, gamma):
    """Arbitrary tables (more than 8 actions included) take the reverse-index path."""
    rng = np.random.default_rng(seed)
    next_state = rng.integers(0, S, (S, A)).astype(np.int32)
    outcome = rng.choice([FAILURE, NEUTRAL, NEUTRAL, NEUTRAL, SUCCESS], size=(S, A)).astype(np.int8)
    ref, sweeps = dense_value_iteration(next_state, outcome, rewards, gamma, 1e-12)
    res = value_iteration(next_state, outcome, rewards=rewards, gamma=gamma, tol=1e-12)
    np.testing.assert_array_equal(res.value, ref)
    assert res.iterations == sweeps


def lowest_optimal(next_state, outcome, value, gamma):
    Q = bellman_q(next_state, outcome, value, (1.0, -1.0, 0.0), gamma)
    return np.argmax(Q, axis=1)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), bins=st.tuples(*[st.integers(2, 6)] * 3),
       p_collide=st.floats(0.0, 0.6), p_motion=st.floats(0.0, 0.4), p_stay=st.floats(0.0, 0.4),
       gamma=st.floats(0.5, 0.99))
def test_shortest_path_takes_the_lowest_optimal_action(seed, bins, p_collide, p_motion, p_stay, gamma):
    """Ties go to the lowest action index, as in value iteration's greedy step, and the values
    are those value iteration converges to, bit for bit."""
    table, goal = one_way_grid_table(seed, bins, p_collide, p_motion, p_stay)
    if not goal.any():
        return
    out = outcomes(table, goal)
    res = shortest_path(table.next_state, out, gamma=gamma)
    assert_optimal(res, table.next_state, out, (1.0, -1.0, 0.0), gamma)
    np.testing.assert_array_equal(res.policy, lowest_optimal(table.next_state, out, res.value, gamma))
    ref, _ = dense_value_iteration(table.next_state, out, (1.0, -1.0, 0.0), gamma, 0.0, max_iter=table.n_states + 2)
    np.testing.assert_array_equal(res.value, ref)
    pi = policy_iteration(table.next_state, out, gamma=gamma)   # warm start: nothing to improve
    assert pi.iterations == 1 and np.array_equal(pi.policy, res.policy)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), S=st.integers(1, 60), A=st.integers(1, 12), gamma=st.floats(0.3, 0.98),
       p_fail=st.floats(0.0, 0.9), p_success=st.sampled_from([0.0, 0.01, 0.1]))
def test_shortest_path_lowest_optimal_action_on_random_graphs(seed, S, A, gamma, p_fail, p_success):
    """Failure-heavy tables too: long forced-collision chains with ties among the moves that
    delay the collision longest."""
    rng = np.random.default_rng(seed)
    next_state = rng.integers(0, S, (S, A)).astype(np.int32)
    p = [p_fail, (1 - p_fail) * (1 - p_success), (1 - p_fail) * p_success]
    outcome = rng.choice(np.array([FAILURE, NEUTRAL, SUCCESS], np.int8), size=(S, A), p=p)
    res = shortest_path(next_state, outcome, gamma=gamma)
    assert_optimal(res, next_state, outcome, (1.0, -1.0, 0.0), gamma)
    np.testing.assert_array_equal(res.policy, lowest_optimal(next_state, outcome, res.value, gamma))


def test_value_iteration_equals_shortest_path_on_a_maze():
    """A 12^3 grid with walls and a walled-in pocket: reachable, doomed and safe states, every
    planner on the same values and policy."""
    rng = np.random.default_rng(3)
    grid = Grid(-np.ones(3), np.ones(3), 12)
    S = grid.n_states
    idx = grid.decode(np.arange(S))
    walls = (idx[:, 0] % 4 == 1) & (idx[:, 1] != (idx[:, 0] * 5) % 12)
    pocket, inner = (idx >= 9).all(axis=1), (idx >= 10).all(axis=1)
    collides = (walls | (rng.random(S) < 0.05) | pocket) & ~inner
    table = Table(grid, grid.next_states(), collides, rng.random((S, 6)) < 0.05,
                  np.zeros((S, 3), np.float32))
    goal = np.zeros(S, dtype=bool)
    goal[np.flatnonzero(~collides)[0]] = True
    out = outcomes(table, goal)
    sp = shortest_path(table.next_state, out)
    vi = value_iteration(table.next_state, out, tol=0.0)
    pi = policy_iteration(table.next_state, out)
    assert sp.iterations > 30 and (sp.value < 0).any() and (sp.value == 0).any()
    for r in (vi, pi):
        np.testing.assert_allclose(r.value, sp.value, atol=1e-12, rtol=0)
        np.testing.assert_array_equal(r.policy, sp.policy)
    np.testing.assert_array_equal(vi.value, sp.value)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), bins=st.tuples(*[st.integers(2, 7)] * 3),
       p_collide=st.floats(0.0, 0.7), p_motion=st.floats(0.0, 0.5), gamma=st.floats(0.5, 0.99),
       rf=st.floats(-3, 0))
def test_outcomes_shortcut_gives_the_general_answer(seed, bins, p_collide, p_motion, gamma, rf):
    """outcomes() hands the planners the table's goal-free peeling; planning on a plain copy
    of the same array (no remembered facts) must give identical values, policy and counts."""
    table, _ = random_grid_table(seed, bins, p_collide, p_motion)
    rng = np.random.default_rng(seed)
    free = np.flatnonzero(~table.collides)
    for trial in range(3):   # several goals on one table: the goal-free part is reused
        goal = np.zeros(table.n_states, dtype=bool)
        goal[rng.choice(free, size=min(free.size, trial + 1), replace=False)] = True
        out = outcomes(table, goal)
        with pytest.raises(ValueError):
            out[0, 0] = SUCCESS      # read-only: remembered facts cannot go stale
        plain = out.copy()
        for fn in (lambda o: shortest_path(table.next_state, o, rewards=(1.0, rf, 0.0), gamma=gamma),
                   lambda o: value_iteration(table.next_state, o, rewards=(1.0, rf, 0.0), gamma=gamma, tol=0.0)):
            a, b = fn(out), fn(plain)
            np.testing.assert_array_equal(a.value, b.value)
            np.testing.assert_array_equal(a.policy, b.policy)
            assert a.iterations == b.iterations
        # the facts belong to this next_state array: another array plans without them
        other = shortest_path(table.next_state.copy(), out, gamma=gamma, rewards=(1.0, rf, 0.0))
        np.testing.assert_array_equal(other.value, shortest_path(table.next_state, plain, gamma=gamma,
                                                                 rewards=(1.0, rf, 0.0)).value)


def test_long_forced_collision_chain():
    """A corridor whose only way is down into a colliding end: state k is forced to collide
    within k steps (depths past 127 included), from the table's peeling and the general one."""
    grid = Grid(np.zeros(3), np.ones(3), (3, 3, 300))
    S = grid.n_states
    idx = grid.decode(np.arange(S))
    corridor = (idx[:, 0] == 1) & (idx[:, 1] == 1)
    collides = ~corridor | (idx[:, 2] == 0)
    motion = np.zeros((S, 6), bool)
    motion[:, 5] = True                                   # moving up joint 3 always collides
    table = Table(grid, grid.next_states(), collides, motion, np.zeros((S, 3), np.float32))
    c = grid.encode([[1, 1, k] for k in range(300)])
    goal = np.zeros(S, dtype=bool)
    goal[c[299]] = True                                   # the top of the corridor, never entered
    out = outcomes(table, goal)
    for o in (out, out.copy()):
        res = shortest_path(table.next_state, o, gamma=0.99)
        k = np.arange(1, 299)
        np.testing.assert_allclose(res.value[c[k]], -0.99 ** (k - 1), rtol=1e-12)
        assert res.value[c[299]] == 0.0 and np.all(res.policy[c[2:299]] == 4)   # down joint 3
        vi = value_iteration(table.next_state, o, gamma=0.99, tol=0.0)
        np.testing.assert_array_equal(vi.value, res.value)


def test_planners_drop_their_per_table_facts_with_the_table():
    """The per-array cache (validity, moves, reverse index) must not keep a table alive."""
    import gc
    import weakref

    grid = Grid(np.zeros(3), np.ones(3), 5)
    ns = grid.next_states()
    out = np.zeros(ns.shape, np.int8)
    out[0, 1] = SUCCESS
    shortest_path(ns, out)
    value_iteration(ns, out)
    irregular = ns.copy()
    irregular[3, 0] = 7
    shortest_path(irregular, out)
    refs = [weakref.ref(ns), weakref.ref(irregular)]
    del ns, irregular
    gc.collect()
    assert all(r() is None for r in refs)


def test_too_many_actions_is_an_error():
    ns = np.zeros((2, 65), np.int32)
    with pytest.raises(ArmtwinError, match="at most 64 actions"):
        shortest_path(ns, np.zeros((2, 65), np.int8))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), tol=st.floats(0.001, 0.5), exact=st.booleans())
def test_goal_states_equal_the_dense_definition(seed, tol, exact):
    """The x prefilter never drops a state: same mask as float32 squared distances over all
    states (tolerances hitting a distance exactly included)."""
    rng = np.random.default_rng(seed)
    grid = Grid(np.zeros(3), np.ones(3), (5, 6, 7))
    S = grid.n_states
    tcp = rng.normal(0, 0.3, (S, 3)).astype(np.float32)
    table = Table(grid, grid.next_states(), rng.random(S) < 0.2, np.zeros((S, 6), bool), tcp)
    goal = tcp[rng.integers(S)].astype(np.float64) + rng.normal(0, 0.05, 3)
    if exact:   # dyadic TCPs and a goal one tolerance away along x: distances equal to it exactly
        tcp[:] = np.round(tcp * 64) / 64
        tol = 0.125
        goal = tcp[rng.integers(S)].astype(np.float64) + [tol, 0.0, 0.0]
    dense = (np.sum((tcp - goal.astype(np.float32)) ** 2, axis=1) <= np.float32(tol) ** 2) & ~table.collides
    if dense.any():
        np.testing.assert_array_equal(goal_states(table, goal, tol), dense)
    else:
        with pytest.raises(ArmtwinError, match="nearest reachable TCP"):
            goal_states(table, goal, tol)


def test_shortest_path_values_are_discounted_distances():
    # a corridor 0-1-2-3 along joint 3, goal state 3
    grid = Grid(np.zeros(3), np.ones(3), (2, 2, 4))
    table = Table(grid, grid.next_states(), np.zeros(16, bool), np.zeros((16, 6), bool),
                  np.zeros((16, 3), np.float32))
    goal = np.zeros(16, bool)
    goal[3] = True
    out = outcomes(table, goal)
    res = shortest_path(table.next_state, out, gamma=0.9)
    assert res.value[2] == pytest.approx(1.0)
    assert res.value[0] == pytest.approx(0.9 ** 2)
    # the far corner (1, 1, 0) is 2 moves back to joint 3 = 0 row plus 3 along it
    far = grid.encode([1, 1, 0])
    assert res.value[far] == pytest.approx(0.9 ** 4)
    path = rollout(res.policy, table.next_state, out, far, 100)
    assert path[-1] == 3 and len(path) == 6
    assert res.iterations == 5


def test_forced_collision_and_safe_states():
    # state 0 can only move into colliding states; state 1 has a neutral self-loop
    next_state = np.array([[2, 2], [1, 2], [2, 2]], dtype=np.int32)
    outcome = np.array([[FAILURE, FAILURE], [NEUTRAL, FAILURE], [FAILURE, SUCCESS]], dtype=np.int8)
    res = shortest_path(next_state, outcome)
    assert res.value.tolist() == [-1.0, 0.0, 1.0]
    assert res.policy.tolist() == [0, 0, 1]


def test_evaluate_policy_on_a_cycle():
    next_state = np.array([[1], [0]], dtype=np.int32)
    outcome = np.zeros((2, 1), np.int8)
    v = evaluate_policy(np.zeros(2, np.int8), next_state, outcome, rewards=(1, -1, 0.5), gamma=0.9)
    np.testing.assert_allclose(v, 0.5 / (1 - 0.9), atol=1e-11)


def test_bad_planner_input():
    ns = np.zeros((3, 2), np.int32)
    oc = np.zeros((3, 2), np.int8)
    with pytest.raises(ArmtwinError, match="neutral 0"):
        shortest_path(ns, oc, rewards=(1, -1, -0.01))
    with pytest.raises(ArmtwinError, match="gamma"):
        value_iteration(ns, oc, gamma=1.0)
    with pytest.raises(ArmtwinError, match="shape"):
        value_iteration(ns, oc[:2])
    with pytest.raises(ArmtwinError, match="unknown planner"):
        plan("astar", ns, oc)
    with pytest.raises(ArmtwinError, match="outside"):
        value_iteration(ns + 5, oc)


# -- grid ------------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(bins=st.tuples(*[st.integers(2, 9)] * 3), seed=st.integers(0, 2**31))
def test_grid_roundtrip_and_neighbours(bins, seed):
    rng = np.random.default_rng(seed)
    lower = rng.uniform(-2, 0, 3)
    upper = lower + rng.uniform(0.1, 3, 3)
    grid = Grid(lower, upper, bins)
    s = rng.integers(0, grid.n_states, 50)
    idx = grid.decode(s)
    assert np.array_equal(grid.encode(idx), s)
    assert np.array_equal(grid.nearest(grid.q(s) + rng.uniform(-0.49, 0.49, (50, 3)) * grid.step_size), s)
    np.testing.assert_allclose(grid.q(0), lower)
    np.testing.assert_allclose(grid.q(grid.n_states - 1), upper)
    ns = grid.next_states()
    for state, i in zip(s, idx):
        for a in range(6):
            j, step = a // 2, (1 if a % 2 else -1)
            k = i.copy()
            k[j] += step
            expect = state if not 0 <= k[j] < bins[j] else grid.encode(k)
            assert ns[state, a] == expect


def test_grid_errors():
    with pytest.raises(ArmtwinError, match="bins must be >= 2 per joint; got 1 for joint 2"):
        Grid(np.zeros(3), np.ones(3), (3, 1, 3))
    with pytest.raises(ArmtwinError, match="below"):
        Grid(np.ones(3), np.ones(3), 4)
    with pytest.raises(ArmtwinError, match="one value per joint"):
        Grid(np.zeros(2), np.ones(3), 4)
    with pytest.raises(ArmtwinError, match="one int or 4 ints"):
        Grid(np.zeros(4), np.ones(4), (3, 3, 3))


@pytest.mark.parametrize("bins", [(4, 3), (3, 2, 4, 3), (2, 3, 2, 2, 3, 2, 2)])
def test_grids_of_any_number_of_joints(bins):
    """n joints: 2n actions, moves one bin along one joint (the derived moves equal the grid's)."""
    from armtwin.rl import derive

    n = len(bins)
    grid = Grid(-np.ones(n), np.ones(n), bins)
    assert grid.n_joints == n and grid.n_actions == 2 * n and grid.n_states == int(np.prod(bins))
    ns = grid.next_states()
    assert ns.shape == (grid.n_states, 2 * n) and np.array_equal(ns, derive.next_states(grid))
    idx = grid.decode(np.arange(grid.n_states))
    for a in range(2 * n):
        j, d = divmod(a, 2)
        moved = idx.copy()
        moved[:, j] += 1 if d else -1
        inside = (moved[:, j] >= 0) & (moved[:, j] < bins[j])
        assert np.array_equal(ns[inside, a], grid.encode(moved[inside]))
        assert np.array_equal(ns[~inside, a], np.flatnonzero(~inside))
    assert np.array_equal(derive.states_q(grid), grid.q(np.arange(grid.n_states)))
    q = grid.q(7 % grid.n_states)
    assert grid.nearest(q) == 7 % grid.n_states


def test_goal_states_and_outcomes():
    grid = Grid(np.zeros(3), np.ones(3), (2, 2, 3))
    S = grid.n_states
    tcp = np.zeros((S, 3), np.float32)
    tcp[:, 0] = np.arange(S) * 0.1
    collides = np.zeros(S, bool)
    collides[5] = True
    motion = np.zeros((S, 6), bool)
    motion[0, 1] = True  # 0 -> 1 along joint 3
    table = Table(grid, grid.next_states(), collides, motion, tcp)
    g = goal_states(table, (0.5, 0, 0), 0.11)
    assert np.flatnonzero(g).tolist() == [4, 6]  # state 5 collides
    out = outcomes(table, g)
    assert out[4, 5] == FAILURE          # 4 -> 5 enters a colliding state
    assert out[0, 1] == FAILURE          # motion collides
    assert out[3, 5] == SUCCESS          # 3 -> 4 enters the goal
    assert out[4, 0] == NEUTRAL          # leaving the grid: stay, neutral even in a goal state
    with pytest.raises(ArmtwinError, match="nearest reachable TCP is 8.9 m away"):
        goal_states(table, (10, 0, 0), 0.01)


def test_sparse_outcomes_equal_the_dense_definition():
    """outcomes() finds the success edges from the goal states; it must equal the definition:
    FAILURE where the move fails, else SUCCESS where it enters a goal state, else NEUTRAL."""
    from armtwin.rl import Grid, Table, outcomes
    from armtwin.rl.transitions import _outcomes_dense

    rng = np.random.default_rng(7)
    grid = Grid([0, 0, 0], [1, 1, 1], (6, 5, 7))
    S = grid.n_states
    table = Table(grid, grid.next_states(), rng.random(S) < 0.2, rng.random((S, 6)) < 0.1,
                  rng.random((S, 3)).astype(np.float32))
    one_way, _ = one_way_grid_table(7, (6, 5, 7), 0.2, 0.1, 0.2)   # moves not undone by their partner
    ns = grid.next_states()
    ns[rng.integers(S, size=20), rng.integers(6, size=20)] = rng.integers(S, size=20)
    irregular = Table(grid, ns, table.collides, table.motion_collides, table.tcp)   # not even grid-like
    for trial in range(5):
        goal = rng.random(S) < 0.05 * (trial + 1)
        for tab in (table, one_way, irregular):
            np.testing.assert_array_equal(outcomes(tab, goal), _outcomes_dense(tab, goal, tab.failure_mask()))
    assert table.symmetric() and not one_way.symmetric() and not irregular.symmetric()


def test_entry_state_and_plan_path_from_between_grid_states():
    """A pose between grid states joins the nearest free neighbour the segment check allows,
    and the planned path ends in the goal; no path is a clear error."""
    from armtwin.rl import Grid, Table, entry_state, plan_path
    from armtwin.errors import ArmtwinError

    grid = Grid([0, 0, 0], [4, 4, 4], 5)                      # unit steps
    S = grid.n_states
    collides = np.zeros(S, dtype=bool)
    collides[grid.encode([1, 1, 1])] = True
    table = Table(grid, grid.next_states(), collides, np.zeros((S, 6), bool), np.zeros((S, 3), np.float32))
    q = np.array([1.1, 1.0, 1.0])                              # next to the colliding state
    s = entry_state(table, q)
    assert not collides[s] and np.abs(grid.q(s) - q).max() <= 1.0
    blocked = grid.q(s)
    s2 = entry_state(table, q, segment_collides=lambda a, b: np.allclose(b, blocked))
    assert s2 != s and not collides[s2]
    goal = np.zeros(S, dtype=bool)
    goal[grid.encode([4, 4, 4])] = True
    path = plan_path(table, goal, q)
    assert goal[path[-1]] and not collides[path].any()
    assert all(int(np.abs(grid.decode(a) - grid.decode(b)).sum()) == 1 for a, b in zip(path, path[1:]))
    walled = collides.copy()
    walled[grid.encode([[4, 4, 3], [4, 3, 4], [3, 4, 4]])] = True
    table2 = Table(grid, grid.next_states(), walled, np.zeros((S, 6), bool), np.zeros((S, 3), np.float32))
    with pytest.raises(ArmtwinError, match="cannot be reached"):
        plan_path(table2, goal, q)
