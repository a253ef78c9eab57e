"""Planning where the table does not fit: the lattice search on the twin, for any number of joints.

The paper's method — the whole table, policy or value iteration, ``P`` for Gymnasium — stays
where ``bins**n`` states fit (:func:`table_fits`, the table builder's own size estimate,
:func:`armtwin.rl.grid.check_grid_cost`). Beyond that, the same grid and the same one-bin moves
are searched implicitly (:func:`armtwin.rl.lattice.plan_lattice`, weighted A*): a state is
checked by the twin's ``in_collision`` and a move by the same motion proof every segment off the
grid gets (:func:`armtwin.rl.pickplace.segment_checker`), both only when the search uses them
and cached (:func:`twin_checks`). The goal is the TCP target's free IK branches
(:func:`armtwin.rl.approach.exact_goal`, the joint-distance heuristic to the nearest one), so the
path ends *at* the target; :func:`armtwin.rl.lattice.shortcut` then straightens it with the same
motion proof.

Everything here takes the robot's size from the robot (``len(ps.lower)``, its model's ``nq``):
nothing assumes three joints. :class:`LatticeLegs` plans pick-and-place's legs the same way
(:mod:`armtwin.rl.pick_approach`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from armtwin.errors import ArmtwinError

from .lattice import DEFAULT_EPSILON, DEFAULT_MAX_EXPANSIONS, JointGoals, Lattice, LatticePath, LazyChecks, \
    SearchStats, path_length, plan_lattice, shortcut

#: grid steps per joint around an exact goal from which the search may join it (the lattice's
#: ``snap``): the goal's cell and one step beyond, so a goal next to an obstacle is joined from a
#: free state farther out
GOAL_SNAP = 2.0


def table_fits(n_states: int) -> tuple[bool, str]:
    """Whether a table of ``n_states`` fits (the table builder's estimate) and, if not, why."""
    from .grid import check_grid_cost

    try:
        check_grid_cost(int(n_states), "table")
    except ArmtwinError as exc:
        return False, str(exc).split("; expected", 1)[0].removeprefix("table: ")
    return True, ""


def grid_states(ps, bins) -> tuple[int, tuple[int, ...]]:
    """``(states, bins per joint)`` of ``ps``'s grid: ``bins`` one int, or one per joint."""
    n = len(ps.lower)
    b = list(np.atleast_1d(np.asarray(bins)).astype(int).tolist())
    if len(b) not in (1, n):
        raise ArmtwinError(f"bins takes one value or one per joint ({n}); got {len(b)}")
    shape = tuple(b * n if len(b) == 1 else b)
    if min(shape) < 2:
        raise ArmtwinError(f"bins must be >= 2 per joint; got {list(shape)}")
    return math.prod(shape), shape


def twin_checks(twin) -> LazyChecks:
    """The lattice's lazy, cached checks on ``twin``: a state is free when the twin finds no
    collision there, a move when the twin's clearance proves the straight segment free (the
    proof of every segment off the grid). The twin's held object counts, as it is when asked."""
    from .pickplace import segment_checker

    seg = segment_checker(twin)
    return LazyChecks(lambda q: not twin.in_collision(q), lambda a, b: not seg(a, b))


@dataclass
class LatticePlan:
    """A lattice plan onto a TCP target: ``path_q (N, n)`` (the shortcut path, the exact start
    first and the IK branch last), ``search`` the search's own path, ``branch`` the branch
    reached, ``tcp_error`` (m) its TCP's distance to the target, ``free_branches`` and
    ``found_branches`` (the IK's)."""

    path_q: np.ndarray
    search: LatticePath
    branch: np.ndarray
    tcp_error: float
    free_branches: int
    found_branches: int

    @property
    def stats(self) -> SearchStats:
        return self.search.stats

    def summary(self) -> dict:
        st = self.stats
        return {"expanded": st.expanded, "generated": st.generated, "state_checks": st.state_checks,
                "move_checks": st.move_checks, "search_seconds": round(st.seconds, 3),
                "search_waypoints": int(len(self.search.q)), "waypoints": int(len(self.path_q)),
                "path_length_rad": round(path_length(self.path_q), 6), "cost": round(float(self.search.cost), 6),
                "epsilon": self.search.epsilon}


def plan_to_target(twin, lattice: Lattice, start, target, *, epsilon: float = DEFAULT_EPSILON,
                   max_expansions: int = DEFAULT_MAX_EXPANSIONS, timeout: float | None = None,
                   progress: Callable[[SearchStats], None] | None = None, progress_every: int = 1000,
                   checks: LazyChecks | None = None, goal=None) -> LatticePlan:
    """Plan from joint state ``start`` to TCP ``target`` on ``lattice`` in ``twin`` (see the
    module docstring). ``goal``: the target's :class:`~armtwin.rl.approach.ExactGoal` when
    found already. Deterministic: the same inputs give the same path."""
    from .approach import exact_goal

    goal = exact_goal(twin, target) if goal is None else goal
    checks = twin_checks(twin) if checks is None else checks
    found = plan_lattice(lattice, start, JointGoals(goal.q, snap=GOAL_SNAP), checks=checks, epsilon=epsilon,
                         max_expansions=max_expansions, timeout=timeout, progress=progress,
                         progress_every=progress_every)
    path = shortcut(found.q, lambda a, b: checks.move(("q",) + tuple(a), ("q",) + tuple(b), a, b))
    branch = goal.q[found.goal]
    err = float(np.linalg.norm(np.asarray(twin.params.tcp(branch), dtype=float) - goal.target))
    return LatticePlan(path_q=path, search=found, branch=branch.copy(), tcp_error=err, free_branches=len(goal),
                       found_branches=goal.found)


class LatticeLegs:
    """Pick-and-place's legs on the lattice (:class:`armtwin.rl.pick_approach.LegPlanner`): from
    ``q_from`` to exactly ``q_to``, searched with checks of their own per held state, then
    shortcut. ``segments``: the task's :class:`~armtwin.rl.pick_approach.HeldSegments`."""

    def __init__(self, segments, lattice: Lattice, *, epsilon: float = DEFAULT_EPSILON,
                 max_expansions: int = DEFAULT_MAX_EXPANSIONS, timeout: float | None = None):
        self.segments, self.lattice = segments, lattice
        self.epsilon, self.max_expansions, self.timeout = epsilon, max_expansions, timeout
        self.checks: dict[bool, LazyChecks] = {}
        self.stats: list[SearchStats] = []

    def _checks(self, held: bool) -> LazyChecks:
        if held not in self.checks:
            seg, twin = self.segments, self.segments.twin

            def state_free(q, held=held):
                seg.hold(held)
                return not twin.in_collision(q)

            self.checks[held] = LazyChecks(state_free, lambda a, b, held=held: seg.free(a, b, held))
        return self.checks[held]

    def to_pose(self, q_from, q_to, held: bool) -> np.ndarray:
        q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
        if self.segments.free(q_from, q_to, held):
            return np.vstack([q_from, q_to])
        checks = self._checks(bool(held))
        found = plan_lattice(self.lattice, q_from, JointGoals(q_to[None], snap=GOAL_SNAP), checks=checks,
                             epsilon=self.epsilon, max_expansions=self.max_expansions, timeout=self.timeout)
        self.stats.append(found.stats)
        return shortcut(found.q, lambda a, b: checks.move(("q",) + tuple(a), ("q",) + tuple(b), a, b))


def lattice_legs(lattice: Lattice, **options) -> Callable[[object], LatticeLegs]:
    """``plan_pick_place(..., legs=lattice_legs(lattice))``: the task's legs on the lattice."""
    return lambda segments: LatticeLegs(segments, lattice, **options)
