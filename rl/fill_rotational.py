"""The table fill for arms with rotational structure (the ``rrr`` family).

When joint 1 turns every link but a base made of z-axis cylinders/spheres about the vertical axis
through the origin (:func:`armtwin.twin.geometry.rotational_structure`), a joint state is
``(q1, p)`` with ``p = (q2, q3)`` a *plane state*, and

- contacts among the moving links and with the ground do not depend on ``q1``: they are decided
  once per plane state in a twin holding only the ground (numpy bounds for every pair its
  clearance asks about, :mod:`armtwin.rl.pairs`; PyBullet for the states they leave open);
- distances to the obstacles are bounded in numpy (:class:`armtwin.rl.field.ObstacleField`):
  the rotational prune clears most ``(q1, p)`` at once, and for the rest the arm's solids give a
  lower bound of the distance and an upper bound of PyBullet's. A state collides where the upper
  bound is a clear penetration and is free where the lower bound is positive; only the states in
  between get a PyBullet check, so every verdict is the twin's;
- motions are proven free by clearance (:mod:`armtwin.rl.motion`): a motion is free when the
  twin's clearance is at least the required margin at every sample, ends included — joint-1
  motions against the obstacles only (self and ground distances do not change under the
  rotation), joint-2/3 motions against self and ground on the plane and against the obstacles.
  The bounds decide most samples; PyBullet measures the ones they leave open, so the motion
  verdicts are exactly those of sampling the twin's clearance.

Flat indices: C order with joint 1 slowest, so state ``s = i1 * P + p`` with ``P = b2 * b3``
(``s % P`` is the plane state, ``s // P`` the joint-1 bin) and the neighbour along joint ``j``
is ``s + strides[j]``.
"""

from __future__ import annotations

import numpy as np

from armtwin.twin.clearance import Clearance
from armtwin.twin.distance import ABOVE, BELOW
from armtwin.twin.geometry import ArmModel, scene_bodies
from armtwin.twin.pool import collides_parallel

from .field import Cells, ObstacleField, _row_min
from .pairs import PairField
from .derive import axis_values
from .bounded import BoundedClearance
from .fill_generic import TIGHT_M, Counted
from .motion import CAP, MoveDisplacements, interior_fractions, motion_plan, motion_samples, prove, refine_unproven

#: the prune clears cells this far beyond the largest margin, so its bound decides every margin
PRUNE_SLACK = 1e-3


def resolve(lower, upper, thresholds, ask) -> np.ndarray:
    """(n,) a value D per row with ``D >= m`` exactly where the twin's distance is at least m,
    for every m in ``thresholds``: from the bounds where they decide, else ``ask(rows)`` (the
    twin's distance at those rows, capped at a dmax >= every threshold)."""
    D = lower - ABOVE        # right for every threshold the bounds decide
    open_ = np.zeros(len(lower), dtype=bool)
    for m in thresholds:
        open_ |= (lower < m + ABOVE) & (upper >= m - BELOW)
    rows = np.flatnonzero(open_)
    if len(rows):
        D[rows] = ask(rows)
    return D


def verdicts(lower, upper, ask) -> tuple[np.ndarray, int]:
    """(n,) collision verdicts: certain from the bounds, else ``ask(rows)``; and how many asked."""
    hit = upper < -BELOW
    rows = np.flatnonzero(~hit & ~(lower > ABOVE))
    if len(rows):
        hit[rows] = ask(rows)
    return hit, len(rows)


class _Band:
    """PyBullet for what the obstacle bounds leave open: obstacle clearance, capped at ``dmax``."""

    def __init__(self, twin, bodies, model):
        names = [b.name for b in bodies]
        self.clear = Clearance(twin, self_pairs=False, ground=False)
        self.cols = [(1, names.index(n[5:])) if n.startswith("held:") else (0, names.index(n))
                     for n in self.clear.names]
        # queries about a primitive thinner than twice the margin read their bound (Clearance)
        thin_arm = not bool(model.solid_exact[:len(model.kinds) - (1 if model.held else 0)].all())
        self.thin = [bodies[o].solid is not None and not bodies[o].exact or (h == 0 and thin_arm) for h, o in self.cols]
        self.queries = 0

    def distances(self, cells: Cells, Q, thresholds, dmax: float) -> np.ndarray:
        """(n,) obstacle clearance per cell as far as ``thresholds`` (all <= dmax) need it."""
        parts = (cells.lower, cells.held()[0])

        def ask(rows):
            self.queries += len(rows)
            lower = np.stack([parts[h][rows, o] for h, o in self.cols], axis=1)
            return self.clear(Q[rows], dmax, lower=lower, bound_only=self.thin)

        return resolve(*cells.overall(), thresholds, ask)


class _Plane:
    """Self and ground on the plane: bounds for every query of the ground-only twin's
    clearance, PyBullet for the rest."""

    def __init__(self, plane_twin, model):
        self.twin = plane_twin
        self.clear = Clearance(plane_twin)
        self.bodies = scene_bodies(plane_twin, ground=True)
        self.pairs = PairField(model, self.clear, self.bodies)
        self.queries = 0

    def evaluate(self, Q, thresholds, dmax: float, with_verdicts: bool):
        """(verdicts or None, D): collision verdicts at Q, and the clearance per state as far as
        ``thresholds`` need it (where the state is free)."""
        L, U = self.pairs.bounds(Q, [0.0, *thresholds] if with_verdicts else thresholds, dmax)
        lo, up = _row_min(L), _row_min(U)
        col = None
        if with_verdicts:
            col, asked = verdicts(lo, up, lambda rows: self.twin.collides_unchecked(Q[rows]))
            self.queries += asked
        keep = np.ones(len(Q), dtype=bool) if col is None else ~col

        def ask(rows):
            self.queries += len(rows)
            return self.clear(Q[rows], dmax, lower=L[rows], bound_only=self.pairs.thin)

        D = np.full(len(Q), -np.inf)
        sel = np.flatnonzero(keep)
        D[sel] = resolve(lo[sel], up[sel], thresholds, lambda rows: ask(sel[rows]))
        return col, D


def fill_rotational(twin, grid, Q, motions, motion_resolution, workers, bar):
    """(collides (S,), motion_up (S, 3), PyBullet queries, uniform interior samples per joint,
    the clearance (m) they need, touch (S, 3): the refused moves where a sample touched);
    ``Q`` is unused (states come from the grid)."""
    b1 = grid.shape[0]
    P = grid.shape[1] * grid.shape[2]
    S = grid.n_states
    ps = twin.params
    q1_ref = float(ps.home[0])
    q1_abs = axis_values(grid, 0)
    q1 = q1_abs - q1_ref                             # joint-1 values, relative to the reference
    plane_q = grid.q(np.arange(P))
    plane_q[:, 0] = q1_ref
    model = ArmModel(twin)                           # its reference is the home pose: q1 = q1_ref
    bodies = scene_bodies(twin)
    field = ObstacleField(model, bodies)
    band = _Band(twin, bodies, model)
    plane_twin = twin.spec().ground_only().build()
    try:
        disp = MoveDisplacements(model, grid)        # a slab's are its whole grid's: the same samples
        n, need = motion_plan(disp.largest(), motion_resolution)
        M = max(need) if motions else 0.0
        plane = _Plane(plane_twin, model)
        m_plane = max(need[1], need[2]) if motions else 0.0
        plane_col, plane_D = plane.evaluate(plane_q, [need[1], need[2]] if motions else [],
                                            m_plane + PRUNE_SLACK, with_verdicts=True)
        assert plane_col is not None
        checks = 0
        cells = field.cells(plane_q, q1, M + PRUNE_SLACK, [0.0, *need] if motions else [0.0], keep=np.repeat(~plane_col[:, None], b1, axis=1))
        s_cells = cells.i * P + cells.p
        collides = np.tile(plane_col, b1)
        hit, asked = verdicts(*cells.overall(), lambda rows: collides_parallel(twin, grid.q(s_cells[rows]), workers, bar))
        collides[s_cells] |= hit
        checks += asked
        motion_up = np.zeros((S, 3), dtype=bool)
        touch = np.zeros((S, 3), dtype=bool)
        if not motions:
            return collides, motion_up, checks + plane.queries, n, need, touch
        free = ~collides
        # the obstacle clearance of every free state, as far as the three margins need it (a
        # lower bound of the twin's, its value where the bounds left it open)
        D = np.full(S, np.inf)
        f = free[s_cells]
        D[s_cells[f]] = band.distances(_take(cells, f), grid.q(s_cells[f]), need, M)
        proof = _Proof(twin, model, plane_twin, plane, grid, disp, n, need, D, plane_D, bodies)
        strides = grid.strides()
        if b1 > 1:                       # joint 1: obstacles only (self and ground distances do not change)
            m = need[0]
            both = free[:-P] & free[P:]
            bad = both & ((D[:-P] < m) | (D[P:] < m))
            for t in interior_fractions(n[0]):
                ang = q1[:-1] + t * grid.step_size[0]
                c = field.cells(plane_q, ang, m + PRUNE_SLACK, [m], keep=(both & ~bad).reshape(b1 - 1, P).T)
                s = c.i * P + c.p
                Qs = grid.q(s)
                Qs[:, 0] = q1_abs[c.i] + t * grid.step_size[0]
                d = band.distances(c, Qs, [m], m)
                bad[s[d < m]] = True
            proof.obstacles(0, np.flatnonzero(bad), motion_up, touch)
            # a plane state whose self or ground clearance is 0 touches all along the turn
            on = np.flatnonzero(both & np.tile(proof.plane_touching(), b1 - 1))
            motion_up[on, 0] = True
            touch[on, 0] = True
        # joints 2 and 3: self and ground on the plane (proven once per plane state), obstacles
        # through the field
        idx = grid.decode(np.arange(P))
        for j in (1, 2):
            m, stride = need[j], int(strides[j])
            p_up = np.flatnonzero(idx[:, j] < grid.bins[j] - 1)
            if len(p_up) == 0:
                continue
            ok_plane = (plane_D[p_up] >= m) & (plane_D[p_up + stride] >= m)
            samples = motion_samples(plane_q[p_up], j, grid.step_size[j], interior_fractions(n[j]), ps.upper[j])
            if n[j]:
                inner = plane.evaluate(samples, [m], m + PRUNE_SLACK, with_verdicts=False)[1] >= m
                ok_plane &= inner.reshape(len(p_up), n[j]).all(axis=1)
            pf = ~plane_col[p_up] & ~plane_col[p_up + stride]
            plane_touch = np.zeros(len(p_up), dtype=bool)
            ok_plane[pf], plane_touch[pf] = proof.plane(j, p_up[pf], ok_plane[pf])
            s_lo = np.arange(b1)[:, None] * P + p_up[None, :]          # (b1, len(p_up))
            both = free[s_lo] & free[s_lo + stride]
            refused = both & ~ok_plane[None, :]
            motion_up[s_lo[refused], j] = True
            touch[s_lo[refused & plane_touch[None, :]], j] = True
            bad = both & ok_plane[None, :] & ((D[s_lo] < m) | (D[s_lo + stride] < m))
            if n[j]:
                keep = np.repeat((both & ok_plane[None, :] & ~bad).T, n[j], axis=0)     # (len(samples), b1)
                c = field.cells(samples, q1, m + PRUNE_SLACK, [m], keep=keep)
                Qs = samples[c.p].copy()
                Qs[:, 0] = q1_abs[c.i]
                d = band.distances(c, Qs, [m], m)
                k = d < m
                bad[c.i[k], c.p[k] // n[j]] = True
            proof.obstacles(j, s_lo[bad], motion_up, touch)
        proof.finish(collides, motion_up, touch)
        checks += band.queries + plane.queries + proof.queries()
        return collides, motion_up, checks, n, need, touch
    finally:
        plane_twin.close()


class _Proof:
    """The moves the uniform samples could not prove, bisected (:func:`armtwin.rl.motion.prove`):
    the obstacle part at explicit states, the plane part (self and ground) once per plane state;
    then the unproven ones once more, finer, against everything (:func:`refine_unproven`)."""

    def __init__(self, twin, model, plane_twin, plane, grid, disp, n, need, D, plane_D, bodies):
        self.twin, self.model, self.grid, self.disp, self.n, self.need = twin, model, grid, disp, n, need
        self.D, self.plane_D = D, plane_D
        self.upper = twin.params.upper
        self.obst = BoundedClearance(twin, model, tight=TIGHT_M, self_pairs=False, ground=False, bodies=bodies)
        self.plane_clear = BoundedClearance(plane_twin, model, tight=TIGHT_M, bodies=plane.bodies)
        # the few states the refinement reads: PyBullet's values (bounds cost more per call), but
        # the bounds' where a primitive thinner than twice the margin makes PyBullet's jump
        self.obst_exact = Counted(Clearance(twin, self_pairs=False, ground=False)) if not self.obst.pairs.thin.any() \
            else self.obst
        self.plane_exact = Counted(Clearance(plane_twin)) if not self.plane_clear.pairs.thin.any() else self.plane_clear
        self.plane_q = grid.q(np.arange(len(plane_D)))
        self.plane_q[:, 0] = float(twin.params.home[0])
        self._plane_c: np.ndarray | None = None
        self.full = BoundedClearance(twin, model)
        # the second pass: few moves, PyBullet's own values (as above)
        self.fine = Counted(Clearance(twin)) if not self.full.pairs.thin.any() else self.full

    def _ends(self, clear, values, states, Q_of, cap, top):
        """Clearance at ``states``: the fill's own value where it is positive (a lower bound of
        the twin's; ``top``, the prune's margin, where the prune cleared the state), the
        clearance asked again where it is not (it may be a loose bound)."""
        c = np.minimum(values[states], top)
        redo = np.flatnonzero(c <= 0)
        if len(redo):
            c[redo] = clear(Q_of(states[redo]), cap)
        return c

    def obstacles(self, j: int, s, motion_up, touch) -> None:
        """Prove the obstacle part of the moves up along joint ``j`` from states ``s``."""
        if len(s) == 0:
            return
        g, stride, cap = self.grid, int(self.grid.strides()[j]), self.need[j] * CAP
        top = max(self.need) + PRUNE_SLACK
        c0 = self._ends(self.obst_exact, self.D, s, g.q, cap, top)
        c1 = self._ends(self.obst_exact, self.D, s + stride, g.q, cap, top)
        p = prove(self.obst, g.q(s), j, g.step_size[j], self.upper[j], self.disp(j, s), self.n[j], self.need[j], c0, c1,
                  swept=_swept(self.obst, j), refine_at=self.obst_exact)
        motion_up[s[~p.free], j] = True
        touch[s[p.touch], j] = True

    def plane(self, j: int, p, ok):
        """(free, touch) of the plane part of the moves up along joint ``j`` from plane states
        ``p`` whose ends are free (``ok``: those the uniform samples proved already)."""
        free, hit = ok.copy(), np.zeros(len(p), dtype=bool)
        todo = np.flatnonzero(~ok)
        if len(todo) == 0:
            return free, hit
        q, stride, cap = p[todo], int(self.grid.strides()[j]), self.need[j] * CAP
        top = max(self.need[1], self.need[2]) + PRUNE_SLACK
        c0 = self._ends(self.plane_exact, self.plane_D, q, self.plane_q.__getitem__, cap, top)
        c1 = self._ends(self.plane_exact, self.plane_D, q + stride, self.plane_q.__getitem__, cap, top)
        r = prove(self.plane_clear, self.plane_q[q], j, self.grid.step_size[j], self.upper[j], self.disp(j, q),
                  self.n[j], self.need[j], c0, c1, swept=_swept(self.plane_clear, j), refine_at=self.plane_exact)
        free[todo], hit[todo] = r.free, r.touch
        return free, hit

    def plane_touching(self) -> np.ndarray:
        """(P,) the plane states whose self or ground clearance is <= 0 (free, but touching)."""
        if self._plane_c is None:
            idx = np.flatnonzero(np.isfinite(self.plane_D) & (self.plane_D <= 0))
            c = np.ones(len(self.plane_D))
            if len(idx):
                c[idx] = self.plane_exact(self.plane_q[idx], 1e-3)
            self._plane_c = c
        return self._plane_c <= 0

    def finish(self, collides, motion_up, touch) -> None:
        refine_unproven(self.fine, self.grid, collides, motion_up, touch, self.disp, self.n, self.need, self.upper,
                        swept=lambda j: _swept(self.full, j))

    def queries(self) -> int:
        """States PyBullet was asked about (each clearance once)."""
        mine = {id(c): c for c in (self.obst, self.plane_clear, self.obst_exact, self.plane_exact, self.full, self.fine)}
        return sum(c.queries for c in mine.values())


def _swept(clear: BoundedClearance, j: int):
    """The swept test of joint ``j``'s moves against the pairs ``clear`` asks about."""
    return lambda Qa, Qb: clear.pairs.swept(Qa, Qb, j)


def _take(c: Cells, sel) -> Cells:
    return Cells(c.p[sel], c.i[sel], c.lower[sel], c.upper[sel],
                 None if c.held_lower is None else c.held_lower[sel],
                 None if c.held_upper is None else c.held_upper[sel])
