"""The motion proof: a move between neighbouring grid states is free when the twin's clearance
along it proves that nothing is touched (numpy only; the clearance comes as a callable).

A move changes joint ``j`` by one grid step. Its *displacement* ``D`` bounds how far any point
of the arm travels over it (a revolute joint: the step times the farthest point's distance from
the axis, which the turn does not change; a prismatic joint: the step itself), so between
motion fractions ``t_a < t_b`` a point travels at most ``D (t_b - t_a)``. If the clearances at
the two samples satisfy ``c_a + c_b > D (t_b - t_a)``, no contact can occur between them: a
point would have to cover ``c_a`` from one side and ``c_b`` from the other. With ``n`` uniform
interior samples a clearance of half their spacing everywhere (``need``) proves the move at
once.

:func:`prove` starts from those uniform samples and, where a gap fails the test, bisects it and
queries the midpoint, until every gap passes (the move is free), a sample touches (clearance
<= 0: the move *touches*), or a gap shrinks below :data:`MIN_GAP_M` of travel (the arm passes
within a few hundredths of a millimetre: the move is *unproven*, and marked colliding). Nothing
thicker than zero is ever tunnelled, and a state close to an obstacle keeps its moves that slide
along or away from it. :func:`refine_unproven` gives the unproven moves a second, finer pass
(:data:`FINE_GAP_M`, a budget of midpoints per move), so a free state is never a dead end only
because the first pass stopped early. Besides sampling, :func:`prove` takes a *swept test*
(:meth:`armtwin.rl.pairs.PairField.swept`) that proves a gap clear as a whole.

:func:`move_displacements` gives ``D`` per move from the arm's covering balls (the farthest
ball for the move's own joint values, not the worst over the grid).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .derive import has_up

#: m: the largest displacement of any arm point between two uniform motion samples
MOTION_RESOLUTION = 0.02
#: m: a gap between motion samples is refined until the arm moves less than this across it; a
#: gap that still fails the clearance test then leaves the move unproven (marked colliding)
MIN_GAP_M = 1e-4
#: m: the same for the second pass over the unproven moves (:func:`refine_unproven`) ...
FINE_GAP_M = 1e-6
#: ... which stops refining a move once it has queried this many midpoints
FINE_BUDGET = 256
#: clearances are queried up to ``need`` times this: a sample at the cap proves its half of a
#: uniform gap strictly (the gap test is strict, so touching is never proven free)
CAP = 1.0 + 1e-6
#: ties within this fraction of D count against the proof (floating point)
_TIE = 1e-9
#: the bisection halves the open gaps this many rounds, then splits what is left in _SPLIT
_HALVINGS = 1
_SPLIT = 8


def interior_fractions(n: int) -> np.ndarray:
    """Interior fractions of a motion with n interior samples."""
    return np.arange(1, n + 1) / (n + 1)


def motion_plan(D, motion_resolution):
    """Uniform interior samples per joint and the clearance every sample needs: with n interior
    samples a point moves at most D / (n + 1) between samples, so a clearance of half that at
    every sample (ends included) proves the continuous motion free."""
    n = [max(0, int(np.ceil(float(D[j]) / motion_resolution)) - 1) for j in range(3)]
    need = [float(D[j]) / (2 * (n[j] + 1)) for j in range(3)]
    return n, need


def step_displacement(step, axis_dist, radii) -> np.ndarray:
    """Largest displacement (m) of any arm point for one grid step along each joint, over the
    states ``axis_dist`` (N, 3, K) describes (:meth:`armtwin.twin.geometry.ArmModel.axis_distances`)."""
    D = np.zeros(3)
    for j in range(3):
        ad = axis_dist[:, j, :]
        fin = np.isfinite(ad)
        if not fin.any():
            continue
        if np.all(ad[fin] == 0):
            D[j] = step[j]          # prismatic: every moved point travels the step
        else:
            D[j] = step[j] * float((ad + radii[None, :])[fin].max())
    return D


class MoveDisplacements:
    """``D`` of every move of a grid (:meth:`__call__`: per joint, for start states ``s``).

    Joint ``j``'s turn keeps every point's distance from its axis, and the joints before it move
    the axis and the arm together, so ``D`` depends only on the joints after ``j``: it is
    computed once for every combination of their grid values (at most ``b2 * b3``), from the
    balls covering every moved solid (:class:`armtwin.twin.geometry.ArmModel`). A slab of a grid
    has the same combinations, so the same ``D``."""

    def __init__(self, model, grid):
        self.grid = grid
        self.tables = []
        for j in range(3):
            later = tuple(int(b) for b in grid.bins[j + 1:])
            U = int(np.prod(later)) if later else 1
            if not model.revolute[j]:
                self.tables.append(np.full(U, float(grid.step_size[j])))
                continue
            Q = np.tile(np.asarray(model.ref, dtype=float), (U, 1))
            sub = np.unravel_index(np.arange(U), later) if later else ()
            for k, jj in enumerate(range(j + 1, 3)):
                Q[:, jj] = grid.axis_values(jj)[sub[k]]
            ad = model.axis_distances(Q, joints=(j,))[:, j, :]
            reach = np.where(np.isfinite(ad), ad + model.ball_radii[None, :], 0.0).max(axis=1)
            self.tables.append(float(grid.step_size[j]) * reach)

    def largest(self) -> np.ndarray:
        """(3,) the largest ``D`` per joint over the grid."""
        return np.array([float(t.max()) for t in self.tables])

    def __call__(self, j: int, s) -> np.ndarray:
        """(n,) ``D`` of the moves along joint ``j`` from states ``s``."""
        idx = self.grid.decode(np.asarray(s, dtype=np.int64))[:, j + 1:]
        if idx.shape[1] == 0:
            return np.full(len(idx), self.tables[j][0])
        key = np.ravel_multi_index(tuple(idx.T), tuple(int(b) for b in self.grid.bins[j + 1:]))
        return self.tables[j][key]


@dataclass
class Proof:
    """The verdicts of :func:`prove` for M moves: ``free`` (proven), ``touch`` (a sample's
    clearance is <= 0), and neither (``unproven``: a gap fell below the minimum travel)."""

    free: np.ndarray
    touch: np.ndarray
    queries: int

    @property
    def unproven(self) -> np.ndarray:
        return ~self.free & ~self.touch


def prove(clearance_at, q_start, j, step, upper, D, n, need, c_start, c_end, *,
          min_gap: float = MIN_GAP_M, budget: int | None = None, swept=None, refine_at=None) -> Proof:
    """Which moves ``q_start[i] -> q_start[i] + step e_j`` (clipped at ``upper``) are proven free.

    ``clearance_at(Q, dmax)``: clearance (m) at joint states Q (N, 3), read as ``dmax`` (one
    value, or one per state) at or above it (a value <= 0 only where the shapes touch); ``D``: the moves' displacement bound (m;
    one for all or one per move); ``n``: uniform interior samples to start from; ``need``: the
    clearance that proves half a uniform gap of the largest ``D`` (the queries read up to a hair
    above it); ``c_start``/``c_end`` (M,): the clearance of the end states (lower bounds of it). A gap ``t_a < t_b``
    is proven when ``c_a + c_b > D (t_b - t_a)``, or by ``swept(Q_a, Q_b)`` ((n,) bool: the arm
    provably keeps clear between the two states, e.g. :meth:`armtwin.rl.pairs.PairField.swept`);
    bisection stops at gaps of ``min_gap`` travel, or after ``budget`` midpoints for one move
    (None: no limit). ``refine_at``: the clearance the refinement reads (default
    ``clearance_at``; few states: PyBullet's own values may cost less than bounds)."""
    M = len(q_start)
    free = np.ones(M, dtype=bool)
    touch = np.zeros(M, dtype=bool)
    if M == 0:
        return Proof(free, touch, 0)
    D = np.broadcast_to(np.asarray(D, dtype=float), (M,))
    c_start, c_end = np.asarray(c_start, dtype=float), np.asarray(c_end, dtype=float)
    touch = (c_start <= 0) | (c_end <= 0)
    free = ~touch
    # the ends alone prove a move whose whole travel they cover, the swept test one that keeps
    # clear as a whole: no samples for them
    todo = np.flatnonzero(free & (D + _TIE * D >= c_start + c_end))
    if len(todo) and swept is not None and n:
        todo = todo[~swept(q_start[todo], _along(q_start, j, step, np.ones(len(todo)), todo, upper))]
    if len(todo) == 0:
        return Proof(free, touch, 0)
    sub = _samples(clearance_at, q_start[todo], j, step, upper, D[todo], n, need, c_start[todo], c_end[todo],
                   min_gap, budget, swept, refine_at)
    free[todo], touch[todo] = sub.free, sub.touch
    return Proof(free, touch, sub.queries)


def _samples(clearance_at, q_start, j, step, upper, D, n, need, c_start, c_end, min_gap, budget, swept, refine_at):
    """:func:`prove` for moves the ends alone do not prove."""
    M = len(q_start)
    free = np.ones(M, dtype=bool)
    touch = np.zeros(M, dtype=bool)
    t = np.concatenate([[0.0], interior_fractions(n), [1.0]])
    c = np.empty((M, len(t)))
    cap = need * CAP
    c[:, 0] = c_start
    c[:, -1] = c_end
    queries = 0
    if n:
        Qs = _along(q_start, j, step, np.tile(t[1:-1], M), np.repeat(np.arange(M), n), upper)
        c[:, 1:-1] = clearance_at(Qs, cap).reshape(M, n)
        queries += len(Qs)
    touch |= np.any(c <= 0, axis=1)
    free &= ~touch
    spent = np.zeros(M, dtype=np.int64)
    # the gaps still to prove: owner move, fractions and clearances of both ends
    own = np.repeat(np.arange(M), len(t) - 1)
    ta, tb = np.tile(t[:-1], M), np.tile(t[1:], M)
    ca, cb = c[:, :-1].ravel(), c[:, 1:].ravel()
    level = 0
    while True:
        keep = free[own]
        own, ta, tb, ca, cb = own[keep], ta[keep], tb[keep], ca[keep], cb[keep]
        d = D[own] * (tb - ta)
        open_ = d + _TIE * D[own] >= ca + cb
        own, ta, tb, ca, cb, d = own[open_], ta[open_], tb[open_], ca[open_], cb[open_], d[open_]
        if len(own) and swept is not None:
            done = swept(_along(q_start, j, step, ta, own, upper), _along(q_start, j, step, tb, own, upper))
            own, ta, tb, ca, cb, d = own[~done], ta[~done], tb[~done], ca[~done], cb[~done], d[~done]
        if len(own) == 0:
            return Proof(free, touch, queries)
        stop = d < 2.0 * min_gap
        k = 2 if level < _HALVINGS else _SPLIT
        if budget is not None:          # a move past its budget stops (its last round may overshoot it)
            stop |= spent[own] > budget
        free[own[stop]] = False
        go = ~stop & free[own]
        own, ta, tb, ca, cb = own[go], ta[go], tb[go], ca[go], cb[go]
        if len(own) == 0:
            return Proof(free, touch, queries)
        # split each gap in k: in halves at first, then (the few gaps left near a contact) finer,
        # in fewer rounds; k depends on the round only, so a move's samples never depend on the others'
        level += 1
        w = (tb - ta) / k
        tm = ta[:, None] + w[:, None] * np.arange(1, k)[None, :]                 # (G, k - 1)
        if k == 2:      # a midpoint matters as far as it proves both halves
            far = 0.5 * D[own] * (tb - ta) + _TIE * D[own] - np.minimum(ca, cb)
        else:           # a point this far proves both its sub-gaps whatever its neighbours read
            far = D[own] * w * (1.0 + 1e-9) + _TIE * D[own]
        far = np.maximum(np.minimum(far, cap) + 1e-12, 1e-9)
        cm = (refine_at or clearance_at)(_along(q_start, j, step, tm.ravel(), np.repeat(own, k - 1), upper),
                                         np.repeat(far, k - 1)).reshape(-1, k - 1)
        queries += cm.size
        np.add.at(spent, own, k - 1)
        hit = own[np.any(cm <= 0, axis=1)]
        free[hit] = False
        touch[hit] = True
        own = np.repeat(own, k)
        ta = np.concatenate([ta[:, None], tm], axis=1).ravel()
        tb = np.concatenate([tm, tb[:, None]], axis=1).ravel()
        ca, cb = np.concatenate([ca[:, None], cm], axis=1).ravel(), np.concatenate([cm, cb[:, None]], axis=1).ravel()


def prove_moves(clearance_at, q_start, j, step, upper, D, n, need, c_start, c_end):
    """:func:`prove`'s ``(free (M,) bool, queries)``."""
    p = prove(clearance_at, q_start, j, step, upper, D, n, need, c_start, c_end)
    return p.free, p.queries


def _along(q_start, j, step, t, owner, upper):
    """States ``q_start[owner] + t * step e_j`` (joint j clipped at ``upper``)."""
    out = q_start[owner].copy()
    out[:, j] = np.minimum(out[:, j] + t * step, upper)
    return out


def motion_samples(Q0, j, step, fractions, upper):
    """States along the motions Q0 -> Q0 + step e_j at ``fractions`` (len(Q0) * len(fractions), 3)."""
    out = np.repeat(Q0, len(fractions), axis=0)
    out[:, j] += np.tile(fractions, len(Q0)) * step
    out[:, j] = np.minimum(out[:, j], upper)
    return out


def free_moves(grid, collides, j: int) -> np.ndarray:
    """Start states of the moves up along joint ``j`` between free states."""
    s = np.flatnonzero(has_up(grid, j))
    return s[~collides[s] & ~collides[s + int(grid.strides()[j])]]


def refine_unproven(clearance_at, grid, collides, motion_up, touch, disp: MoveDisplacements, n, need, upper,
                    swept=None) -> int:
    """Prove the unproven moves (refused, none of their samples touching) again with a finer
    minimum gap (:data:`FINE_GAP_M`; a move stops after about :data:`FINE_BUDGET` midpoints), with
    ``clearance_at`` the whole clearance of a state (``swept(j)``: the swept test of joint
    ``j``'s moves, or None); ``motion_up``/``touch`` (S, 3) are updated in place. Returns the
    queries."""
    queries = 0
    strides = grid.strides()
    open_ = np.flatnonzero((motion_up & ~touch).ravel())     # the proof refuses moves between free states only
    for j in range(3):
        s = open_[open_ % 3 == j] // 3
        if len(s) == 0:
            continue
        ends = np.unique(np.concatenate([s, s + int(strides[j])]))
        c_ends = clearance_at(grid.q(ends), need[j] * CAP)
        queries += len(ends)
        c0, c1 = c_ends[np.searchsorted(ends, s)], c_ends[np.searchsorted(ends, s + int(strides[j]))]
        p = prove(clearance_at, grid.q(s), j, grid.step_size[j], upper[j], disp(j, s), n[j], need[j], c0, c1,
                  min_gap=FINE_GAP_M, budget=FINE_BUDGET, swept=None if swept is None else swept(j))
        motion_up[s[p.free], j] = False
        touch[s[p.touch], j] = True
        queries += p.queries
    return queries


def refusals_by_row(grid, motion_up, touch) -> np.ndarray:
    """(b1, 2) int: per joint-1 row of the move's start state, the moves (between free states:
    the only ones the proof refuses) refused because a sample touched, and those left unproven."""
    P = grid.n_states // int(grid.bins[0])
    out = np.zeros((int(grid.bins[0]), 2), dtype=np.int64)
    row = np.arange(grid.n_states) // P
    for j in range(3):
        hit = motion_up[:, j] & touch[:, j]
        out[:, 0] += np.bincount(row[hit], minlength=len(out))
        out[:, 1] += np.bincount(row[motion_up[:, j] & ~hit], minlength=len(out))
    return out
