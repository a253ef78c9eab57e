"""Lattice search: weighted A* on the implicit joint grid, for any number of joints (arrays and
callables only; no simulator).

Where a table of ``bins**n`` states cannot exist (six or seven joints), :func:`plan_lattice`
plans on the same grid and the same actions without building it: a :class:`Lattice` spans
``lower .. upper`` with ``bins`` points per joint (the values :class:`armtwin.rl.Grid` gives),
and a move changes one joint by one bin. Nothing is enumerated up front: a state is a flat index
(C order, as ``np.ravel_multi_index``), its neighbours are index arithmetic.

**Lazy checks.** States and moves are checked through two callables, ``state_free(q) -> bool``
and ``move_free(q_a, q_b) -> bool`` (a straight joint segment; the twin's motion proof, or any
checker), only when the search is about to *use* them: a successor is queued optimistically
with the cost of its move, and its state and the move from its parent are checked when it comes
off the queue (Lazy Weighted A*, Cohen, Phillips and Likhachev 2014). A failed move re-queues the
state through its next-best expanded neighbour. Every verdict is cached (:class:`LazyChecks`,
shareable between searches); ``move_free`` may assume both ends are free.

**Weighted A*, not ARA*.** ``f = g + epsilon * h``. ARA*'s anytime loop returns whatever path it
improved to when time runs out — the answer would depend on the machine's speed — while a plan
here must be reproducible: the same inputs give the same path (ties go to the smaller ``h``,
then the smaller state index, then the smaller parent index). ``epsilon`` (default
:data:`DEFAULT_EPSILON`) trades optimality for expansions: with a consistent heuristic the path
costs at most ``epsilon`` times the optimum (no re-expansions, Likhachev et al. 2003), and at
``epsilon = 1`` it is optimal.

**Costs** are joint-space distances, ``sum_j weights[j] |dq_j|`` (default weights 1: the L1
length in rad, or m for a prismatic joint), for grid moves and for the exact segments at both
ends alike.

**Exact ends.** The start is a joint state anywhere in the limits: the search leaves it on
straight segments to the grid states of its cell (its nearest corners). The goal is one of

- :class:`JointGoals` — exact joint states (IK branches): from a grid state within ``snap`` bins
  of one (default: its cell) a straight segment joins it, checked lazily like a move — so the
  path ends *at* the goal, not at the nearest grid state;
- :class:`TcpGoal` — a TCP point: from a grid state whose TCP is within ``radius`` of it, an
  inverse-kinematics solution seeded there (``solve(q) -> q_goal | None``) is joined by a
  straight segment (search-based arm planners' "snap" primitive);
- a callable ``goal(q) -> bool`` over grid states (the path ends on the grid).

**Limits.** ``max_expansions`` and ``timeout`` (s) stop the search with an
:class:`~armtwin.errors.ArmtwinError` that says how far it got; ``progress(stats)`` is called
every ``progress_every`` expansions with a :class:`SearchStats`.

Heuristics that know the scene (a breadth-first distance over a voxel grid of the free
workspace) are in :mod:`armtwin.rl.lattice_heuristics`; :func:`shortcut` straightens a path
with the same ``move_free``; :func:`exact_approach` is the exact final approach for a planner
that ends on the grid (a table's).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from typing import Callable, Hashable

import numpy as np

from armtwin.errors import ArmtwinError

from .lattice_grid import Lattice

__all__ = ["DEFAULT_EPSILON", "DEFAULT_MAX_EXPANSIONS", "JointGoals", "Lattice", "LatticePath", "LazyChecks",
           "SearchStats", "TcpGoal", "exact_approach", "joint_distance", "path_length", "plan_lattice", "shortcut"]

StateFree = Callable[[np.ndarray], bool]
MoveFree = Callable[[np.ndarray, np.ndarray], bool]
#: a heuristic maps joint states ``Q (k, n)`` to ``(k,)`` lower bounds of the cost to go
Heuristic = Callable[[np.ndarray], np.ndarray]

#: the default inflation of the heuristic (weighted A*'s epsilon)
DEFAULT_EPSILON = 3.0
#: the default expansion budget
DEFAULT_MAX_EXPANSIONS = 100_000
#: the virtual node of the exact start
START = -1
_TINY = 1e-12
#: f values are compared to this many decimals: sums of the same steps in another order differ in
#: the last bits, and those bits must not break the ties (the smaller h, then the state index)
_F_DIGITS = 9


class LazyChecks:
    """``state_free`` and ``move_free`` behind a cache, with counters: each distinct state and
    (unordered) move is asked at most once. Share one between searches in the same scene."""

    def __init__(self, state_free: StateFree, move_free: MoveFree) -> None:
        self.state_free = state_free
        self.move_free = move_free
        self._states: dict[Hashable, bool] = {}
        self._moves: dict[tuple[Hashable, Hashable], bool] = {}
        #: how often each callable was called (cache misses)
        self.state_checks = 0
        self.move_checks = 0

    def state(self, key: Hashable, q: np.ndarray) -> bool:
        hit = self._states.get(key)
        if hit is None:
            self.state_checks += 1
            hit = self._states[key] = bool(self.state_free(q))
        return hit

    def move(self, key_a: Hashable, key_b: Hashable, q_a: np.ndarray, q_b: np.ndarray) -> bool:
        if np.array_equal(q_a, q_b):
            return True
        k = (key_a, key_b) if _rank(key_a) <= _rank(key_b) else (key_b, key_a)
        hit = self._moves.get(k)
        if hit is None:
            self.move_checks += 1
            hit = self._moves[k] = bool(self.move_free(q_a, q_b))
        return hit

    @property
    def checked_moves(self) -> set[tuple[Hashable, Hashable]]:
        """The (unordered) node pairs whose move was checked."""
        return set(self._moves)


def _rank(key: Hashable) -> tuple:
    """Orders grid states (ints) before exact states (tuples) without comparing the two."""
    return (0, key) if isinstance(key, int) else (1, key)


# --------------------------------------------------------------------------------- goals
@dataclass(frozen=True)
class JointGoals:
    """Exact joint goals ``q (k, n)`` (e.g. IK branches), joined from any grid state within
    ``snap`` bins of one in every joint (default 1: the goal's cell) by a straight segment."""

    q: np.ndarray
    snap: float = 1.0


@dataclass(frozen=True)
class TcpGoal:
    """A TCP target: from a grid state whose ``tcp(Q (k, n)) -> (k, 3)`` lies within ``radius``
    (m) of ``target``, ``solve(q_seed) -> q_goal | None`` (inverse kinematics seeded there, e.g.
    :func:`armtwin.rl.ik.ik_from_seed`) gives the exact goal state, joined by a straight segment."""

    target: np.ndarray
    tcp: Callable[[np.ndarray], np.ndarray]
    solve: Callable[[np.ndarray], "np.ndarray | None"]
    radius: float = 0.05


GoalSpec = "JointGoals | TcpGoal | Callable[[np.ndarray], bool] | np.ndarray"


def joint_distance(weights: np.ndarray | None = None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The search's cost metric ``sum_j weights[j] |a_j - b_j|`` (broadcasting over leading axes)."""
    if weights is None:
        return lambda a, b: np.abs(np.asarray(a) - np.asarray(b)).sum(axis=-1)
    w = np.asarray(weights, dtype=float)
    return lambda a, b: (w * np.abs(np.asarray(a) - np.asarray(b))).sum(axis=-1)


# --------------------------------------------------------------------------------- results
@dataclass
class SearchStats:
    """How far a search got: states ``expanded`` (taken off the queue, checked free and
    expanded), ``generated`` (queued at least once), the callables' calls, ``seconds``, and the
    smallest heuristic value among the expanded states (``nearest``; 0 at a goal)."""

    expanded: int = 0
    generated: int = 0
    state_checks: int = 0
    move_checks: int = 0
    seconds: float = 0.0
    nearest: float = math.inf

    def line(self) -> str:
        return (f"{self.expanded:,} states expanded, {self.generated:,} generated, {self.state_checks:,} state and "
                f"{self.move_checks:,} move checks in {self.seconds:.2f} s")


@dataclass
class LatticePath:
    """A lattice plan: ``q (N, n)`` the joint waypoints, the exact start first and the exact goal
    last (consecutive waypoints: a straight segment each, every one checked free); ``states``
    the flat lattice states in between; ``cost`` in the search's metric; ``goal`` the index of the
    :class:`JointGoals` row reached (-1 otherwise); ``epsilon`` the inflation used (the path costs
    at most ``epsilon`` times the optimum for a consistent heuristic); ``stats``."""

    q: np.ndarray
    states: np.ndarray
    cost: float
    goal: int
    epsilon: float
    stats: SearchStats


# --------------------------------------------------------------------------------- search
def plan_lattice(lattice: Lattice, start, goal, state_free: StateFree | None = None,
                 move_free: MoveFree | None = None, *, checks: LazyChecks | None = None,
                 heuristic: Heuristic | None = None, epsilon: float = DEFAULT_EPSILON,
                 weights=None, max_expansions: int = DEFAULT_MAX_EXPANSIONS, timeout: float | None = None,
                 progress: Callable[[SearchStats], None] | None = None, progress_every: int = 1000) -> LatticePath:
    """Weighted A* with lazy checks from joint state ``start`` to ``goal`` (see the module
    docstring). ``goal``: :class:`JointGoals`, a ``(k, n)`` array of exact goal states (the same),
    :class:`TcpGoal`, or a callable over grid states. ``heuristic``: default the joint distance to
    the nearest :class:`JointGoals` row (consistent), else 0 (Dijkstra). Give ``checks`` to share
    cached verdicts, else ``state_free`` and ``move_free``."""
    if checks is None:
        if state_free is None or move_free is None:
            raise ArmtwinError("plan_lattice needs state_free and move_free (or checks=LazyChecks(...))")
        checks = LazyChecks(state_free, move_free)
    return _Search(lattice, start, goal, checks, heuristic, epsilon, weights, max_expansions, timeout, progress,
                   progress_every).run()


class _Search:
    def __init__(self, lattice: Lattice, start, goal, checks: LazyChecks, heuristic, epsilon, weights,
                 max_expansions, timeout, progress, progress_every) -> None:
        self.L = lattice
        n = lattice.n
        self.start = lattice.check_q(start, "start")
        self.checks = checks
        eps = float(epsilon)
        if not (math.isfinite(eps) and eps >= 1.0):
            raise ArmtwinError(f"epsilon must be a finite number >= 1; got {epsilon!r}")
        self.eps = eps
        self.w = np.ones(n) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
        if self.w.shape != (n,) or not np.all(np.isfinite(self.w)) or np.any(self.w <= 0):
            raise ArmtwinError(f"weights must be {n} positive finite numbers; got {np.ravel(self.w).tolist()}")
        self.dist = joint_distance(self.w)
        if int(max_expansions) < 1:
            raise ArmtwinError(f"max_expansions must be >= 1; got {max_expansions}")
        self.max_expansions = int(max_expansions)
        if timeout is not None and not (float(timeout) > 0 and math.isfinite(float(timeout))):
            raise ArmtwinError(f"timeout must be a positive number of seconds; got {timeout!r}")
        self.timeout = None if timeout is None else float(timeout)
        self.progress, self.progress_every = progress, max(1, int(progress_every))
        self._goal(goal, heuristic)
        self.move_cost = self.w * lattice.step_size
        self.stats = SearchStats()
        self.node_q: dict[int, np.ndarray] = {}
        self.node_idx: dict[int, np.ndarray] = {}

    def _goal(self, goal, heuristic) -> None:
        n = self.L.n
        self.joint_goals: np.ndarray | None = None
        self.tcp_goal: TcpGoal | None = None
        self.region: Callable[[np.ndarray], bool] | None = None
        if isinstance(goal, np.ndarray) or (isinstance(goal, (list, tuple)) and not callable(goal)):
            goal = JointGoals(np.asarray(goal, dtype=float))
        if isinstance(goal, JointGoals):
            G = np.asarray(goal.q, dtype=float)
            G = G.reshape(1, -1) if G.ndim == 1 else G
            if G.ndim != 2 or G.shape[1] != n or len(G) == 0:
                raise ArmtwinError(f"joint goals must be a (k, {n}) array with k >= 1; got shape {np.shape(goal.q)}")
            for i, g in enumerate(G):
                self.L.check_q(g, f"goal {i + 1}")
            if not float(goal.snap) >= 1.0:
                raise ArmtwinError(f"snap must be >= 1 bin (the goal's cell); got {goal.snap}")
            self.joint_goals, self.snap = G, float(goal.snap) * self.L.step_size * (1.0 - 1e-9)
            if heuristic is None:
                dist = self.dist
                heuristic = lambda Q: np.min(dist(np.asarray(Q)[:, None, :], G[None]), axis=1)  # noqa: E731
        elif isinstance(goal, TcpGoal):
            self.tcp_goal = goal
            self.target = np.asarray(goal.target, dtype=float).reshape(3)
            if not float(goal.radius) > 0:
                raise ArmtwinError(f"the TCP goal's radius must be > 0 m; got {goal.radius}")
        elif callable(goal):
            self.region = lambda q: bool(goal(q))
        else:
            raise ArmtwinError(f"goal must be JointGoals, a (k, {n}) array, a TcpGoal or a callable; got {type(goal).__name__}")
        self.informed = heuristic is not None
        self.h_fn = heuristic if heuristic is not None else (lambda Q: np.zeros(len(Q)))
        self.goal_q: dict[int, np.ndarray] = {}        # virtual goal node -> its exact joint state
        self.goal_row: dict[int, int] = {}
        self.offers: dict[int, list[tuple[int, float]]] = {}   # virtual goal node -> (parent, cost)

    # -- nodes --------------------------------------------------------------------------
    def q_of(self, s: int) -> np.ndarray:
        if s >= 0:
            q = self.node_q.get(s)
            return self.L.q(s) if q is None else q
        return self.start if s == START else self.goal_q[s]

    def key_of(self, s: int) -> Hashable:
        if s >= 0:
            return s
        return ("q",) + tuple(float(v) for v in self.q_of(s))

    def h_new(self, Q: np.ndarray) -> np.ndarray:
        vals = np.asarray(self.h_fn(Q), dtype=float).reshape(-1)
        if vals.shape != (len(Q),) or not vals.min() >= 0.0:
            raise ArmtwinError(f"the heuristic must return {len(Q)} numbers >= 0 (inf: the goal cannot be "
                               f"reached); got {vals.tolist()[:5]}")
        return vals

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> LatticePath:
        self.t0 = time.perf_counter()
        n = self.L.n
        self.g: dict[int, float] = {START: 0.0}
        self.parent: dict[int, int] = {}
        self.best: dict[int, tuple[float, int]] = {}
        self.dead: set[int] = set()
        self.failed: set[tuple[int, int]] = set()
        self.hcache: dict[int, float] = {}
        self.node_q.clear()
        self.node_idx.clear()
        self.seen: set[int] = set()
        self.heap: list[tuple[float, float, int, int, float]] = []
        # the 2n moves: row 2j lowers joint j by one bin, row 2j + 1 raises it
        self.D = np.zeros((2 * n, n), dtype=np.int64)
        self.D[0::2][np.arange(n), np.arange(n)] = -1
        self.D[1::2][np.arange(n), np.arange(n)] = 1
        self.dflat = [d * st for st in self.L.strides for d in (-1, 1)]
        self.dcost = [float(c) for c in np.repeat(self.move_cost, 2)]
        self.top = self.L.bins - 1
        self.best_node, self.start_corners = START, set(self.L.corners(self.start))
        if not self.checks.state(self.key_of(START), self.start):
            raise ArmtwinError(f"the start {np.round(self.start, 4).tolist()} collides; expected a free start")
        self.expand(START, 0.0)
        heap, g, dead, best = self.heap, self.g, self.dead, self.best
        while heap:
            f, hs, s, p, gs = heapq.heappop(heap)
            if s in g or s in dead or best.get(s) != (gs, p):
                continue                                                   # stale or closed
            self.budget()
            q_s = self.q_of(s)
            if not self.checks.state(self.key_of(s), q_s):
                dead.add(s)
                best.pop(s, None)
                continue
            if not self.checks.move(self.key_of(p), self.key_of(s), self.q_of(p), q_s):
                self.failed.add((p, s))
                self.requeue(s)
                continue
            g[s], self.parent[s] = gs, p
            if s < 0 or (self.region is not None and self.region(q_s)):
                return self.result(s)
            self.stats.expanded += 1
            if hs < self.stats.nearest:
                self.stats.nearest, self.best_node = hs, s
            if self.progress is not None and self.stats.expanded % self.progress_every == 0:
                self.progress(self.snapshot())
            self.expand(s, gs)
        raise ArmtwinError(f"no collision-free path on the lattice ({' x '.join(map(str, self.L.shape))} bins) from the "
                           f"start to the goal: every state reachable from the start was expanded "
                           f"({self.snapshot().line()}); expected a goal connected to the start (try more bins)")

    def budget(self) -> None:
        why = None
        if self.stats.expanded >= self.max_expansions:
            why = f"max_expansions={self.max_expansions:,}"
        elif self.timeout is not None and time.perf_counter() - self.t0 > self.timeout:
            why = f"the timeout of {self.timeout:g} s"
        if why is None:
            return
        st = self.snapshot()
        near = np.round(self.q_of(self.best_node), 3).tolist()
        where = (f"; the state nearest the goal by the heuristic is {st.nearest:.4g} from it (joint state {near})"
                 if self.informed else "")
        raise ArmtwinError(f"lattice search stopped at {why} without reaching the goal: {st.line()}{where}; expected a "
                           "reachable goal (raise the limit, or a larger epsilon)")

    def snapshot(self) -> SearchStats:
        st = self.stats
        st.state_checks, st.move_checks = self.checks.state_checks, self.checks.move_checks
        st.seconds = time.perf_counter() - self.t0
        return SearchStats(st.expanded, st.generated, st.state_checks, st.move_checks, st.seconds, st.nearest)

    def offer(self, s: int, parent: int, g_new: float, h_s: float) -> None:
        cur = self.best.get(s)
        if cur is not None and not g_new < cur[0] - _TINY:
            return
        if s not in self.seen:
            self.seen.add(s)
            self.stats.generated += 1
        self.best[s] = (g_new, parent)
        heapq.heappush(self.heap, (round(g_new + self.eps * h_s, _F_DIGITS), h_s, s, parent, g_new))

    def offer_grid(self, s: int, gs: float, states: list[int], I: np.ndarray, costs: list[float]) -> None:
        """Queue grid states ``states`` (bin indices ``I``) from ``s`` at ``gs + costs``."""
        if not states:
            return
        hc, nq, ni = self.hcache, self.node_q, self.node_idx
        Q = self.L.q_of_index(I)
        new = [k for k, c in enumerate(states) if c not in hc]
        if new:
            for k, v in zip(new, self.h_new(Q[new]).tolist()):
                c = states[k]
                hc[c], nq[c], ni[c] = v, Q[k], I[k]
        for c, cost in zip(states, costs):
            hv = hc[c]
            if hv < math.inf:
                self.offer(c, s, gs + cost, hv)

    def expand(self, s: int, gs: float) -> None:
        q_s = self.q_of(s)
        g, dead = self.g, self.dead
        if s == START:
            succ = [c for c in sorted(self.start_corners) if c not in dead and c not in g]
            I = np.array([self.L.decode(c) for c in succ], dtype=np.int64).reshape(-1, self.L.n)
            self.offer_grid(s, gs, succ, I, [float(v) for v in self.dist(q_s, self.L.q_of_index(I))])
        else:
            idx = self.node_idx.get(s)
            if idx is None:
                idx = np.array(self.L.decode(s), dtype=np.int64)
            ok = np.empty(2 * self.L.n, dtype=bool)
            ok[0::2] = idx > 0
            ok[1::2] = idx < self.top
            rows = [r for r in np.flatnonzero(ok).tolist() if (s + self.dflat[r]) not in g
                    and (s + self.dflat[r]) not in dead]
            self.offer_grid(s, gs, [s + self.dflat[r] for r in rows], idx + self.D[rows],
                            [self.dcost[r] for r in rows])
        self.goal_edges(s, q_s, gs)

    def goal_edges(self, s: int, q_s: np.ndarray, gs: float) -> None:
        if self.joint_goals is not None:
            near = np.all(np.abs(self.joint_goals - q_s) < self.snap, axis=1)
            for b in np.flatnonzero(near):
                node = -2 - int(b)
                self.goal_q.setdefault(node, self.joint_goals[b])
                self.goal_row[node] = int(b)
                c = float(self.dist(q_s, self.joint_goals[b]))
                self.offers.setdefault(node, []).append((s, c))
                if node not in self.g and node not in self.dead:
                    self.offer(node, s, gs + c, 0.0)
        elif self.tcp_goal is not None:
            tg = self.tcp_goal
            if float(np.linalg.norm(np.asarray(tg.tcp(q_s[None]))[0] - self.target)) > tg.radius:
                return
            q_goal = tg.solve(q_s)
            if q_goal is None:
                return
            q_goal = np.asarray(q_goal, dtype=float).reshape(self.L.n)
            node = -2 - len(self.goal_q)
            self.goal_q[node] = q_goal
            c = float(self.dist(q_s, q_goal))
            self.offers[node] = [(s, c)]
            self.offer(node, s, gs + c, 0.0)

    def requeue(self, s: int) -> None:
        """After the move into ``s`` failed: queue ``s`` through its best expanded neighbour whose
        move into it is not known to fail (Lazy Weighted A*'s next candidate parent)."""
        self.best.pop(s, None)
        cands: list[tuple[float, int]] = []
        if s < 0:
            cands = [(self.g[p] + c, p) for p, c in self.offers.get(s, []) if (p, s) not in self.failed]
            h_s = 0.0
        else:
            idx = self.L.decode(s)
            for j, st in enumerate(self.L.strides):
                for d in (-1, 1):
                    p = s + d * st
                    if 0 <= idx[j] + d < self.L.shape[j] and p in self.g and (p, s) not in self.failed:
                        cands.append((self.g[p] + float(self.move_cost[j]), p))
            if s in self.start_corners and (START, s) not in self.failed:
                cands.append((float(self.dist(self.start, self.L.q(s))), START))
            h_s = self.hcache.get(s, 0.0)
        if cands:
            g_new, p = min(cands)
            self.best[s] = (g_new, p)
            heapq.heappush(self.heap, (round(g_new + self.eps * h_s, _F_DIGITS), h_s, s, p, g_new))

    def result(self, s: int) -> LatticePath:
        nodes = [s]
        while nodes[-1] != START:
            nodes.append(self.parent[nodes[-1]])
        nodes.reverse()
        st = self.snapshot()
        st.nearest = 0.0
        Q = np.array([self.q_of(v) for v in nodes])
        Q = Q[np.r_[True, np.any(Q[1:] != Q[:-1], axis=1)]]          # a start on the grid is its own state
        return LatticePath(q=Q,
                           states=np.array([v for v in nodes if v >= 0], dtype=np.int64),
                           cost=self.g[s], goal=self.goal_row.get(s, -1), epsilon=self.eps, stats=st)


# --------------------------------------------------------------------------------- exact ends on a table
def exact_approach(lattice: Lattice, goals, state_free: StateFree, move_free: MoveFree,
                   usable: Callable[[int], bool] | None = None) -> tuple[int, int]:
    """The exact final approach for a planner that ends on the grid (a table's): ``(state, k)`` —
    the first goal row ``goals[k]`` (e.g. IK branches, in the caller's order of preference) with a
    grid state of its cell (nearest first, ties by index) that is free, accepted by ``usable``
    (e.g. "the table reaches the goal from here") and joined to it by a free straight segment.
    ArmtwinError naming what failed when none is."""
    G = np.atleast_2d(np.asarray(goals, dtype=float))
    if G.ndim != 2 or G.shape[1] != lattice.n or len(G) == 0:
        raise ArmtwinError(f"goals must be a (k, {lattice.n}) array with k >= 1; got shape {np.shape(goals)}")
    tried = blocked = 0
    for k, g in enumerate(G):
        if not state_free(g):
            continue
        cells = lattice.corners(g)
        cells.sort(key=lambda c: (float(np.abs(lattice.q(c) - g).sum()), c))
        for c in cells:
            q_c = lattice.q(c)
            if not state_free(q_c) or (usable is not None and not usable(c)):
                continue
            tried += 1
            if move_free(q_c, g):
                return c, k
            blocked += 1
    free_goals = sum(bool(state_free(g)) for g in G)
    if free_goals == 0:
        raise ArmtwinError(f"none of the {len(G)} goal states is collision-free; expected a free IK branch")
    raise ArmtwinError(f"no grid state next to the {free_goals} free goal states joins one on a free straight segment "
                       f"({tried} free grid states tried, {blocked} segments blocked); expected a goal clear of the "
                       "obstacles by about a grid step (try more bins)")


# --------------------------------------------------------------------------------- after the search
def shortcut(path, move_free: MoveFree, *, passes: int = 2) -> np.ndarray:
    """A shorter path through the same start and goal: from each waypoint, the farthest later one a
    straight segment reaches free (``move_free``), found by halving then bisecting the jump
    (deterministic; consecutive waypoints of ``path`` are taken as free). Up to ``passes`` passes,
    until one changes nothing."""
    P = np.asarray(path, dtype=float)
    for _ in range(max(1, int(passes))):
        out, i, N = [P[0]], 0, len(P)
        while i < N - 1:
            out.append(P[i := _farthest_free(P, i, move_free)])
        changed = len(out) != len(P)
        P = np.array(out)
        if not changed:
            break
    return P


def _farthest_free(P: np.ndarray, i: int, move_free: MoveFree) -> int:
    """The farthest waypoint after ``i`` that a free straight segment from ``P[i]`` reaches, as
    found by trying the last one, halving the jump until one is free, then bisecting between that
    and the nearest blocked one (freedom is not monotone along a path: a heuristic, but a
    deterministic one; ``i + 1`` is free by assumption)."""
    N = len(P)
    if i + 1 >= N - 1 or move_free(P[i], P[N - 1]):
        return N - 1
    ok, bad, j = i + 1, N - 1, N - 1
    while True:
        j = i + (j - i) // 2
        if j <= i + 1:
            break
        if move_free(P[i], P[j]):
            ok = j
            break
        bad = j
    while bad - ok > 1:
        mid = (ok + bad) // 2
        if move_free(P[i], P[mid]):
            ok = mid
        else:
            bad = mid
    return ok


def path_length(path, *, ord: int | float = 2) -> float:
    """The joint-space length of a piecewise-straight path (N, n): the sum of the segments' norms
    (``ord=2``: Euclidean, the usual comparison; 1: the lattice's metric with unit weights)."""
    P = np.asarray(path, dtype=float)
    if len(P) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(P, axis=0), ord=ord, axis=1).sum())
