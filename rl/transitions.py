"""Transition tables as plain arrays, goal sets and outcomes (numpy only).

A :class:`Table` holds what the twin says about a :class:`~armtwin.rl.grid.Grid` of ``n``
joints, and none of it depends on a goal: ``next_state`` (S, A) int32 (A actions: ``2 n`` on
the grid's own moves), ``collides`` (S,) bool, ``motion_collides`` (S, A) bool (the motion
between neighbours collides) and ``tcp`` (S, 3) float32. A goal adds
``goal_states`` and ``outcomes``; only that part is recomputed for a new goal.

A table filled by the twin stores only ``collides`` and the motion proof ``motion_up``; the rest
is derived on first use (:mod:`armtwin.rl.derive`): the grid gives ``next_state``, a move collides
when an end state collides or its proof failed, and the TCPs come from the URDF's chain.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError
from armtwin.values import MAX_DISTANCE_M, vec3

from . import derive
from .grid import Grid
from .graph import Graph
from .planners import FAILURE, NEUTRAL, SUCCESS, _derive

__all__ = ["Table", "goal_states", "outcomes", "SUCCESS", "FAILURE", "NEUTRAL"]


def _array(arr, shape, dtype, name) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.shape != shape:
        raise ArmtwinError(f"table array {name} has shape {arr.shape}; expected {shape}")
    return np.ascontiguousarray(arr, dtype=dtype)


class Table:
    """Goal-independent transition table of a grid (see the module docstring).

    ``Table(grid, next_state, collides, motion_collides, tcp)`` takes explicit arrays (any
    deterministic table); ``Table(grid, collides=..., motion_up=..., tcp_fn=...)`` is a table of
    the grid's own moves that derives ``next_state``, ``motion_collides`` and (calling ``tcp_fn()``)
    ``tcp`` when first read. ``key`` is the sha256 cache key (URDF, scene, grid, held-object
    radius); ``meta`` holds JSON-able provenance (robot name, URDF hash, scene hash, held radius,
    fill statistics).
    """

    def __init__(self, grid: Grid, next_state: ArrayLike | None = None, collides: ArrayLike | None = None, motion_collides: ArrayLike | None = None, tcp: ArrayLike | None = None,
                 key: str = "", meta: dict | None = None, *, motion_up: ArrayLike | None = None,
                 tcp_fn: Callable[[], np.ndarray] | None = None):
        S = grid.n_states
        self.grid = grid
        self.key = key
        self.meta = dict(meta or {})
        if collides is None:
            raise ArmtwinError("a table needs its collision verdicts (collides)")
        self.collides = _array(collides, (S,), bool, "collides")
        n, A = grid.n_joints, grid.n_actions
        self.motion_up = None if motion_up is None else _array(motion_up, (S, n), bool, "motion_up")
        if (motion_up is None) == (motion_collides is None):
            raise ArmtwinError(f"a table takes either motion_collides (S, {A}) or the motion proof motion_up (S, {n})")
        self._grid_moves = next_state is None
        if next_state is not None:
            A = int(np.shape(next_state)[-1]) if np.ndim(next_state) == 2 else A
        self._next_state = None if next_state is None else _array(next_state, (S, A), np.int32, "next_state")
        if self._next_state is not None and (self._next_state.min() < 0 or self._next_state.max() >= S):
            raise ArmtwinError("table next_state refers to states outside the grid")
        if self.motion_up is not None and self._next_state is not None:
            raise ArmtwinError("a table with a motion proof (motion_up) moves as its grid does; give no next_state")
        self._motion = None if motion_collides is None else _array(motion_collides, (S, A), bool, "motion_collides")
        self._tcp = None if tcp is None else _array(tcp, (S, 3), np.float32, "tcp")
        if tcp is None and tcp_fn is None:
            raise ArmtwinError("a table needs its TCPs (tcp) or a function that derives them (tcp_fn)")
        self._tcp_fn = tcp_fn
        self._fail: np.ndarray | None = None
        self._base: np.ndarray | None = None
        self._symmetric: bool | None = None

    @property
    def n_states(self) -> int:
        return self.grid.n_states

    @property
    def grid_moves(self) -> bool:
        """True when the table moves as its grid does (next states derived, not stored)."""
        return self._grid_moves

    @property
    def next_state(self) -> np.ndarray:
        if self._next_state is None:
            self._next_state = derive.next_states(self.grid)
        return self._next_state

    @property
    def motion_collides(self) -> np.ndarray:
        if self._motion is None:
            assert self.motion_up is not None       # a table holds one or the other
            self._motion = derive.motion_verdicts(self.grid, self.collides, self.motion_up)
        return self._motion

    @property
    def tcp(self) -> np.ndarray:
        if self._tcp is None:
            assert self._tcp_fn is not None
            self._tcp = _array(self._tcp_fn(), (self.n_states, 3), np.float32, "tcp")
        return self._tcp

    @property
    def tcp_derived(self) -> bool:
        """True when the TCPs come from ``tcp_fn`` (a file need not store them)."""
        return self._tcp_fn is not None

    def failure_mask(self) -> np.ndarray:
        """(S, A) bool: the move ends in a colliding state or its motion collides (stays never
        fail). Computed once per table, reused for every goal."""
        fail = self._fail
        if fail is None:
            if self.motion_up is not None:     # derived verdicts already hold both ends
                fail = self.motion_collides
            else:
                own = np.arange(self.n_states, dtype=np.int32)[:, None]
                stay = self.next_state == own
                fail = (self.collides[self.next_state] | self.motion_collides) & ~stay
            self._fail = fail
        return fail

    def symmetric(self) -> bool:
        """Every move is undone by its partner action (``a ^ 1``), as on ``Grid.next_states``;
        checked once per table (a table of its grid's own moves is)."""
        if self._symmetric is None:
            self._symmetric = True if self._grid_moves else Graph(self.next_state).symmetric()
        return self._symmetric


def goal_states(table: Table, goal_xyz: ArrayLike, tolerance: float) -> np.ndarray:
    """(S,) bool: free (non-colliding) states whose TCP lies within ``tolerance`` (m) of
    ``goal_xyz``. Raises ArmtwinError naming the nearest reachable TCP distance if none does."""
    goal = vec3(goal_xyz, "goal", limit=MAX_DISTANCE_M)
    tolerance = float(tolerance)
    if not 0 < tolerance <= MAX_DISTANCE_M:
        raise ArmtwinError(f"tolerance must be a positive distance of at most {MAX_DISTANCE_M:g} m; got {tolerance}")
    g32 = goal.astype(np.float32)
    tol2 = np.float32(tolerance) ** 2
    # squared distances in float32, summed x + y + z as np.sum does, for the states whose x
    # alone is close enough (the sum of the others cannot make a state closer)
    dx = table.tcp[:, 0] - g32[0]
    near = np.flatnonzero(np.multiply(dx, dx, out=dx) <= tol2)
    near = near[~table.collides[near]]
    d = table.tcp[near] - g32
    d2 = np.sum(d * d, axis=1)
    mask = np.zeros(table.n_states, dtype=bool)
    mask[near[d2 <= tol2]] = True
    if not mask.any():
        free = ~table.collides
        if not free.any():
            raise ArmtwinError("every grid state collides; no goal can be reached (check the scene)")
        d2 = np.sum((table.tcp[free] - g32) ** 2, axis=1)
        nearest = float(np.sqrt(d2.min()))
        raise ArmtwinError(f"no collision-free grid state has its TCP within {tolerance:.4g} m of "
                           f"goal {goal.round(4).tolist()}; the nearest reachable TCP is "
                           f"{nearest:.4g} m away (raise the tolerance, use more bins, or move the goal)")
    return mask


def outcomes(table: Table, goal_mask: ArrayLike) -> np.ndarray:
    """(S, A) int8: FAILURE where the move collides (state or motion), SUCCESS where it enters
    a goal state, NEUTRAL otherwise (also every stay at the grid's edge).

    Only the edges into the goal states depend on the goal: they are found from the goal states
    through the grid's reverse moves (action ``a ^ 1`` undoes ``a``), so a new goal costs
    O(goal states) on top of copying the goal-independent part. The planners remember what they
    need about the result (see :func:`armtwin.rl.planners.shortest_path`), so it is read-only:
    copy it to change it.
    """
    goal_mask = np.asarray(goal_mask, dtype=bool)
    if goal_mask.shape != (table.n_states,):
        raise ArmtwinError(f"goal mask must have shape ({table.n_states},); got {goal_mask.shape}")
    fail = table.failure_mask()
    if table._base is None:
        table._base = np.where(fail, np.int8(FAILURE), np.int8(NEUTRAL)).astype(np.int8)
    if not table.symmetric():    # the moves into a goal state are not the reverse of its own
        return _outcomes_dense(table, goal_mask, fail)
    out = table._base.copy()
    goals = np.flatnonzero(goal_mask)
    nb = table.next_state[goals]                                  # (G, A)
    succ_u, succ_a = [], []
    for b in range(nb.shape[1]):
        u = nb[:, b]
        u, a = u[u != goals], b ^ 1
        u = u[~fail[u, a]]
        out[u, a] = SUCCESS
        succ_u.append(u)
        succ_a.append(np.full(u.size, a))
    _derive(out, table.next_state, table._base, np.concatenate(succ_u), np.concatenate(succ_a))
    return out


def _outcomes_dense(table: Table, goal_mask, fail) -> np.ndarray:
    own = np.arange(table.n_states, dtype=np.int32)[:, None]
    enter = goal_mask[table.next_state] & (table.next_state != own)
    out = np.zeros(fail.shape, dtype=np.int8)
    out[enter] = SUCCESS
    out[fail] = FAILURE
    return out
