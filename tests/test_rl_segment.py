"""A straight joint segment proven free (armtwin.rl.segment): the proof on pure arrays (a point
among balls, where the true answer is known), the motion rates against PyBullet's own link
motion, every twin segment check against a dense PyBullet sweep, and the entry into the grid
through several nearby states with errors that say why."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.errors import ArmtwinError
from armtwin.rl.segment import MIN_GAP_M, SegmentChecker, prove_segment

ROBOTS = ["hebi-rrr", "makeblock-rrp"]
#: balls (centre, radius) a point "arm" must miss: joint space is the point's position
BALLS = np.array([[0.5, 0.5, 0.5, 0.2], [0.2, 0.8, 0.3, 0.1], [0.8, 0.2, 0.7, 0.15]])


def ball_clearance(Q, dmax):
    """Exact clearance of a point at Q (N, 3) among :data:`BALLS`, capped at dmax."""
    d = np.linalg.norm(np.asarray(Q)[:, None, :] - BALLS[None, :, :3], axis=2) - BALLS[None, :, 3]
    return np.minimum(d.min(axis=1), dmax)


def _hits(a, b, n: int = 4001) -> bool:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return bool((ball_clearance(a + t * (b - a), 1.0) <= 0).any())


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6))
def test_a_segment_proven_free_misses_every_ball(xs):
    a, b = np.array(xs[:3]), np.array(xs[3:])
    proof = prove_segment(ball_clearance, np.ones(3), a, b)
    if proof.free:
        assert not _hits(a, b)
    else:                        # blocked where it touches, or where it passes too close to prove
        assert proof.q is not None and proof.clearance is not None and proof.t is not None
        assert np.allclose(proof.q, a + proof.t * (b - a))
        assert proof.clearance < 2 * MIN_GAP_M


def test_the_proof_is_tight_and_names_where_it_fails():
    r = BALLS[0, 3]
    c = BALLS[0, :3]
    # a chord through the first ball: blocked inside it
    through = prove_segment(ball_clearance, np.ones(3), c - [0.3, 0, 0], c + [0.3, 0, 0])
    assert not through.free and np.linalg.norm(through.q - c) <= r
    # passing 1 mm outside it is proven free; 0.05 mm outside is too close to prove
    for gap, free in ((1e-3, True), (5e-5, False)):
        off = c + [0, 0, r + gap]
        proof = prove_segment(ball_clearance, np.ones(3), off - [0.3, 0, 0], off + [0.3, 0, 0])
        assert proof.free is free, gap
    # a segment that does not move is free where the state is, blocked inside a ball
    assert prove_segment(ball_clearance, np.ones(3), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]).free
    assert not prove_segment(ball_clearance, np.ones(3), c, c).free
    # a rate that understates the motion is the caller's bug; a larger one costs only queries
    slow = prove_segment(ball_clearance, np.full(3, 4.0), [0, 0, 0.1], [1, 0, 0.1])
    fast = prove_segment(ball_clearance, np.ones(3), [0, 0, 0.1], [1, 0, 0.1])
    assert slow.free and fast.free and slow.queries > fast.queries


def test_the_checker_says_what_blocks():
    checker = SegmentChecker(ball_clearance, np.ones(3), contacts=lambda q: [("link3", "ball")])
    c = BALLS[0, :3]
    assert checker(c - [0.3, 0, 0], c + [0.3, 0, 0])
    assert checker.explain(c - [0.3, 0, 0], c + [0.3, 0, 0]).startswith("link3-ball at [")
    assert not checker([0, 0, 0], [0.05, 0, 0]) and checker.explain([0, 0, 0], [0.05, 0, 0]) == ""
    assert checker.queries > 0


# ---------------------------------------------------------------------------------- the twin
@pytest.fixture(scope="module", params=ROBOTS)
def twin(request):
    from armtwin.twin import Twin
    from armtwin.urdf import load_robot

    ps = load_robot(request.param)
    with Twin(ps, "default") as tw:
        yield tw


def test_the_rates_bound_how_fast_every_link_moves(twin):
    """PyBullet's own link frames and centres of mass, and the covering balls' farthest points,
    never move faster than the rates say, in states across the whole joint range."""
    from armtwin.rl.pickplace import segment_checker
    from armtwin.twin.geometry import ArmModel

    ps = twin.params
    rates = segment_checker(twin).checker().rates
    rng = np.random.default_rng(3)
    Q = rng.uniform(ps.lower, ps.upper, size=(300, 3))
    model = ArmModel(twin)
    reach = model.axis_distances(Q) + model.ball_radii[None, None, :]          # inf where a joint does not move a ball
    for j in range(3):
        r = reach[:, j, :]
        assert r[np.isfinite(r)].max() <= rates[j] + 1e-9
    h = 1e-4
    for q in Q[:40]:
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = h if q[j] + h <= ps.upper[j] else -h
            a, b = _link_points(twin, q), _link_points(twin, q + dq)
            # PyBullet reports link states in single precision (~1e-7 m)
            assert np.linalg.norm(b - a, axis=1).max() <= h * rates[j] + 2e-7


def _link_points(twin, q) -> np.ndarray:
    """Every link's frame origin and centre of mass (world), at q."""
    from armtwin.twin.geometry import ArmModel

    model = ArmModel(twin, ref=q)
    return np.vstack([model.com_pos, model.point])


def test_every_twin_segment_proven_free_is_free_on_a_dense_sweep(twin):
    from armtwin.rl.pickplace import segment_checker

    ps = twin.params
    seg = segment_checker(twin)
    rng = np.random.default_rng(11)
    proven = blocked = 0
    while proven + blocked < 80:
        a = rng.uniform(ps.lower, ps.upper)
        if twin.in_collision(a):
            continue
        b = np.clip(a + rng.normal(0.0, 0.12, 3) * (ps.upper - ps.lower), ps.lower, ps.upper)
        t = np.linspace(0.0, 1.0, 600)[:, None]
        dense = twin.check_batch(a + t * (b - a))[0].any()
        if not seg(a, b):
            proven += 1
            assert not dense, (a, b)
        else:
            blocked += 1
            if dense:
                assert seg.explain(a, b)        # what blocks it, and where
    assert proven >= 20 and blocked >= 5


def test_a_held_object_is_part_of_the_proof(twin):
    """The checker follows the twin's held object: a state with the TCP just above the ground is
    free with the gripper empty and blocked with a sphere larger than the gap."""
    from armtwin.rl.pickplace import segment_checker
    from armtwin.rl.targets import ik_solutions

    ps = twin.params
    seg = segment_checker(twin)
    floor = twin.scene.ground_z if twin.scene.ground_z is not None else -np.inf
    target = {"rrr": (0.35, -0.05, 0.06), "rrp": (0.17, 0.05, -0.105)}[ps.family.name]
    q, err = ik_solutions(ps, target)
    q = next(qi for qi, e in zip(q, err) if e < 1e-4 and not twin.in_collision(qi))
    gap = twin.tcp(q)[2] - floor
    assert not seg(q, q)
    twin.set_held(gap + 0.01)
    try:
        assert seg(q, q) and seg.explain(q, q).startswith("ground-held at")
    finally:
        twin.set_held(None)
    assert not seg(q, q)


# ---------------------------------------------------------------------------------- entry
def _table(collides, motion=None):
    from armtwin.rl import Grid, Table

    grid = Grid([0, 0, 0], [8, 8, 8], 9)                       # unit steps
    S = grid.n_states
    motion = np.zeros((S, 6), dtype=bool) if motion is None else motion
    return grid, Table(grid, grid.next_states(), collides, motion, np.zeros((S, 3), np.float32))


class Wall:
    """segment_collides for the pure tables: blocked when the segment crosses the plane
    x = ``x`` below y = ``y_top``; says so (``blocking``) as the twin's checker does."""

    def __init__(self, x, y_top):
        self.x, self.y_top = x, y_top

    def _cross(self, a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if (a[0] - self.x) * (b[0] - self.x) > 0 or a[0] == b[0]:
            return None
        t = (self.x - a[0]) / (b[0] - a[0])
        q = a + t * (b - a)
        return q if q[1] < self.y_top else None

    def __call__(self, a, b):
        return self._cross(a, b) is not None

    def blocking(self, a, b):
        q = self._cross(a, b)
        return None if q is None else ("link3-wall", q)


class Everywhere(Wall):
    """Blocks every segment at its start (the start itself collides)."""

    def _cross(self, a, b):
        return np.asarray(a, dtype=float)


def test_the_entry_reaches_past_a_pocket_to_a_state_that_leads_to_the_goal():
    """The 3 x 3 x 3 block around the start is a pocket walled in from the goal; a free state
    three steps away leads there: the entry joins it (on a segment the checker allows); walled in
    all round, the search widens."""
    from armtwin.rl import plan_path
    from armtwin.rl.paths import entry_state, neighbour_states

    grid, _ = _table(np.zeros(9 ** 3, dtype=bool))
    collides = np.zeros(grid.n_states, dtype=bool)
    walls = np.setdiff1d(neighbour_states(grid, [2, 2, 2], 3), neighbour_states(grid, [2, 2, 2], 1))
    collides[walls] = True
    exit_ = grid.encode([5, 2, 2])
    collides[exit_] = False                                    # one free state in the walls, outside
    _, table = _table(collides)
    goal = np.zeros(grid.n_states, dtype=bool)
    goal[grid.encode([8, 8, 8])] = True
    q = np.array([2.1, 2.0, 1.9])
    free = lambda a, b: False                                  # noqa: E731 - every segment allowed
    assert entry_state(table, q, free) != exit_                # nearest first without a goal
    path = plan_path(table, goal, q, segment_collides=free)
    assert path[0] == exit_ and goal[path[-1]]
    # walled in all round: the search widens beyond the walls, where a segment is not blocked ...
    collides[exit_] = True
    walled = _table(collides)[1]
    path = plan_path(walled, goal, q, segment_collides=free)
    assert np.abs(grid.decode(path[0]) - 2).max() > 3 and goal[path[-1]]
    # ... and says so when every segment out through the walls is blocked
    inside = lambda a, b: bool(np.abs(np.asarray(b) - 2).max() > 1.5)      # noqa: E731
    with pytest.raises(ArmtwinError, match="no free grid state that leads to the goal within 9 steps of joint state "
                                           r"\[2.1, 2.0, 1.9\] is reachable on a straight segment proven free"):
        plan_path(walled, goal, q, segment_collides=inside)
    with pytest.raises(ArmtwinError, match="none of the 27 free grid states within 1 steps of it leads there"):
        plan_path(walled, goal, q)                 # no segment check: the 3 x 3 x 3 block only


def test_a_start_that_cannot_join_says_why():
    from armtwin.rl.paths import entry_state, pose_goal

    grid, table = _table(np.zeros(9 ** 3, dtype=bool))
    q = np.array([3.4, 3.0, 3.0])
    wall = Wall(3.5, 9.0)                                      # every state with x >= 4 is behind it
    s = entry_state(table, q, wall)
    assert grid.decode(s)[0] <= 3
    with pytest.raises(ArmtwinError) as exc:
        entry_state(table, q, Everywhere(0.0, 0.0))
    assert "collides in the twin (link3-wall at [3.4, 3.0, 3.0])" in str(exc.value)
    far = Wall(3.45, 9.0)
    with pytest.raises(ArmtwinError) as exc:                   # only states behind the wall lead to the goal
        reach = np.zeros(table.n_states, dtype=bool)
        reach[grid.encode(np.array([[5, 3, 3], [6, 3, 3]]))] = True
        entry_state(table, q, far, reachable=reach)
    msg = str(exc.value)
    assert "segments to the 2 nearest are blocked (blocked by link3-wall: 2; the nearest at [3.45" in msg
    assert pose_goal(table, q, wall)[s]
    with pytest.raises(ArmtwinError, match="no free grid state within 9 steps"):
        entry_state(_table(np.ones(9 ** 3, dtype=bool))[1], q, wall)


def test_a_plan_goes_back_the_way_the_arm_came_when_its_part_of_the_grid_leads_nowhere():
    """Two halves of the grid joined by no move (every move across x = 4.5 fails) and every
    straight segment across blocked above y = 2: the arm, far in one half, cannot join the goal's
    half; the plan retraces the trail the arm came along (each segment re-proven) to where it can."""
    from armtwin.rl.paths import plan_joint_path

    grid, _ = _table(np.zeros(9 ** 3, dtype=bool))
    S = grid.n_states
    idx = grid.decode(np.arange(S))
    motion = np.zeros((S, 6), dtype=bool)
    motion[idx[:, 0] == 4, 1] = True                            # no move from x = 4 up to x = 5 ...
    motion[idx[:, 0] == 5, 0] = True                            # ... nor back down
    _, table = _table(np.zeros(S, dtype=bool), motion)
    goal = np.zeros(S, dtype=bool)
    goal[grid.encode([0, 0, 0])] = True
    trail = np.array([[1.0, 1.0, 1.0], [3.0, 1.0, 1.0], [4.0, 1.0, 1.0], [4.6, 1.0, 1.0]])
    start = np.array([8.0, 8.0, 8.0])

    def across(a, b):
        return bool(min(a[0], b[0]) < 4.5 < max(a[0], b[0]) and max(a[1], b[1]) > 2)

    with pytest.raises(ArmtwinError, match="no free grid state that leads to the goal within 9 steps"):
        plan_joint_path(table, goal, start, segment_collides=across)
    path = plan_joint_path(table, goal, start, segment_collides=across, trail=trail)
    assert np.allclose(path[0], start) and np.allclose(path[1], trail[-1])
    assert grid.decode(grid.nearest(path[2]))[0] <= 4 and goal[grid.nearest(path[-1])]
    assert not any(across(a, b) for a, b in zip(path, path[1:]))
    # the way back is blocked too: the first error stands
    with pytest.raises(ArmtwinError, match="no free grid state that leads to the goal"):
        plan_joint_path(table, goal, start, segment_collides=lambda a, b: across(a, b) or min(a[0], b[0]) < 7 < max(a[0], b[0]),
                        trail=trail)
