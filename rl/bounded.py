"""The twin's collision verdicts and clearance, with PyBullet asked only where numpy bounds
leave the answer open (for fills that need the clearance's value, not only a threshold).

- :class:`BoundedClearance` answers ``clearance(Q, dmax)`` for any joint states exactly as
  ``Clearance(twin)`` does as far as the value can matter: ``dmax`` where the bounds
  (:class:`armtwin.rl.pairs.PairField`) prove the clearance is at least that, a negative number
  where they prove a penetration (a caller may only use its sign), PyBullet's value elsewhere;
  ``collides(Q)`` gives the twin's verdicts the same way.
- :func:`grid_states` gives verdicts and clearance for every state of a grid. When joint 1 turns
  the whole arm about a vertical axis (anywhere: the base need not be symmetric), the pairs that
  turn with the arm (link against link, against the ground) are bounded once per plane state and
  the rest (scene bodies, the base) through the rotational prune of
  :class:`armtwin.rl.field.ObstacleField`.
"""

from __future__ import annotations

import numpy as np

from armtwin.twin.clearance import Clearance
from armtwin.twin.distance import ABOVE, BELOW, Solids
from armtwin.twin.geometry import POSE_TOL, Body, scene_bodies
from armtwin.twin.pool import collides_parallel

from .derive import axis_values, states_q
from .field import ObstacleField, _row_min
from .pairs import PairField

#: states per block of bound computations (bounds the temporaries)
CHUNK = 1 << 16
#: the prune clears cells this far beyond ``dmax``
SLACK = 1e-3


class BoundedClearance:
    """``Clearance(twin)`` and the twin's verdicts, PyBullet only for what bounds leave open.

    ``tight`` (m): where the bounds are this close together, the clearance reads as the lower
    bound without asking PyBullet (never more than PyBullet's value: a proof built on it stays
    sound, and may only be a hair more cautious); 0 asks PyBullet wherever the value matters.
    ``self_pairs``/``ground``: include the arm's link-link pairs / the ground plane (as
    :class:`~armtwin.twin.clearance.Clearance` has them); ``bodies``: the twin's
    :func:`~armtwin.twin.geometry.scene_bodies` with the ground, if the caller has them."""

    def __init__(self, twin, model, tight: float = 0.0, *, self_pairs: bool = True, ground: bool = True, bodies=None):
        self.twin = twin
        self.tight = float(tight)
        self.clear = Clearance(twin, self_pairs=self_pairs, ground=ground)
        if bodies is None:
            bodies = scene_bodies(twin, ground=True)
        self.pairs = PairField(model, self.clear, bodies)
        self.queries = 0

    def _bounds(self, Q, thresholds, dmax):
        parts = [self.pairs.bounds(Q[a:a + CHUNK], thresholds, dmax) for a in range(0, len(Q), CHUNK)]
        if not parts:
            return np.zeros((0, len(self.clear.queries))), np.zeros((0, len(self.clear.queries)))
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def __call__(self, Q, dmax) -> np.ndarray:
        """The clearance at joint states Q (N, 3) as far as ``dmax`` (one value, or one per state)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, 3)
        dmax = np.array(np.broadcast_to(np.asarray(dmax, dtype=float), (len(Q),)))
        parts = [self.pairs.closest(Q[a:a + CHUNK], dmax[a:a + CHUNK] + SLACK) for a in range(0, len(Q), CHUNK)]
        if not parts:
            return np.zeros(0)
        lo, up, L = (np.concatenate([p[k] for p in parts]) for k in range(3))
        out = dmax.copy()
        pen = up < -BELOW
        out[pen] = up[pen]
        near = ~pen & (lo < dmax + ABOVE)
        if self.tight > 0.0:
            sure = near & (up - lo <= self.tight) & (lo > ABOVE)
            out[sure] = np.minimum(lo[sure] - POSE_TOL, dmax[sure])   # the kinematic model's checked slack
            near &= ~sure
        rows = np.flatnonzero(near)
        if len(rows):
            out[rows] = self.clear(Q[rows], dmax[rows], lower=L[rows], bound_only=self.pairs.thin)
            self.queries += len(rows)
        return out

    def collides(self, Q, workers: int = 1, bar=None) -> np.ndarray:
        Q = np.asarray(Q, dtype=float).reshape(-1, 3)
        L, U = self._bounds(Q, [0.0], SLACK)
        lo, up = _row_min(L), _row_min(U)
        hit = up < -BELOW
        rows = np.flatnonzero(~hit & ~(lo > ABOVE))
        if len(rows):
            hit[rows] = collides_parallel(self.twin, Q[rows], workers, bar)
            self.queries += len(rows)
        return hit


def _aabb(S: Solids) -> tuple[np.ndarray, np.ndarray]:
    c, R, h = S.c[0], S.R[0], S.half[0]
    if S.kind == "box":
        ext = np.abs(R) @ h
    elif S.kind == "cylinder":
        u = R[:, 2]
        ext = np.abs(u) * h[2] + h[0] * np.sqrt(np.maximum(1.0 - u * u, 0.0))
    else:
        ext = np.full(3, h[0])
    return c - ext, c + ext


def turning(model) -> bool:
    """Joint 1 is revolute about a vertical axis and moves every link (the ground and the
    link-link pairs turn with the arm)."""
    return bool(model.revolute[0] and abs(abs(model.omega[0][2]) - 1.0) < 1e-9 and np.all(model.link_joint >= 0))


def grid_states(twin, model, grid, dmax: float, workers: int = 1, bar=None):
    """(collides (S,), clearance (S,) as ``BoundedClearance`` reads it, PyBullet queries) for
    every state of ``grid``; the clearance of colliding states is -inf."""
    S = grid.n_states
    if not turning(model):
        bc = BoundedClearance(twin, model)
        Q = states_q(grid)
        col = bc.collides(Q, workers, bar)
        out = np.full(S, -np.inf)
        out[~col] = bc(Q[~col], dmax)
        return col, out, bc.queries
    b1 = grid.shape[0]
    P = S // b1
    q1_ref = float(model.ref[0])
    q1_abs = axis_values(grid, 0)
    plane_q = grid.q(np.arange(P))
    plane_q[:, 0] = q1_ref
    clear = Clearance(twin)
    bodies = scene_bodies(twin, ground=True)
    # the queries that turn with the arm, bounded per plane state; the others through the field
    turns = []
    for k, ((_, _, la, lb, _), name) in enumerate(zip(clear.queries, clear.names)):
        if name in ("ground", "held:ground") or (name == "self" and la >= 0 and lb >= 0):
            turns.append(k)
    pairs = PairField(model, clear, bodies)
    L_plane, U_plane = pairs.bounds(plane_q, [0.0, dmax], dmax + SLACK, only=turns)
    others = [k for k in range(len(clear.queries)) if k not in turns]
    lo_p, up_p = _row_min(L_plane[:, turns]), _row_min(U_plane[:, turns])
    # the base's solids as bodies, checked against the links the twin checks them against
    fixed = [b for b in bodies if b.name != "ground"]
    K = len(model.kinds)
    solids_for: list = [np.arange(K)] * len(fixed)
    arm = [k for k in range(K) if not (model.held and k == K - 1)]
    base_links = {lb if la == -1 else la for (_, _, la, lb, _), name in zip(clear.queries, clear.names)
                  if name == "self" and -1 in (la, lb)}
    for n, B in enumerate(model.base):
        lo, hi = _aabb(B)
        fixed.append(Body(f"base solid {n}", -1, B, (lo, hi), np.inf, bool(model.base_exact[n])))
        solids_for.append(np.array([k for k in arm if int(model.solid_link[k]) in base_links], dtype=int))
    field = ObstacleField(model, fixed, solids_for=solids_for)
    cells = field.cells(plane_q, q1_abs - q1_ref, dmax + SLACK, [0.0, dmax],
                        keep=np.repeat((up_p >= -BELOW)[:, None], b1, axis=1))
    s_cells = cells.i * P + cells.p
    lo, up = np.tile(lo_p, b1), np.tile(up_p, b1)
    c_lo, c_up = cells.overall()
    lo[s_cells] = np.minimum(lo[s_cells], c_lo)
    up[s_cells] = np.minimum(up[s_cells], c_up)
    outside = np.ones(S, dtype=bool)
    outside[s_cells] = False
    lo[outside] = np.minimum(lo[outside], dmax + SLACK)
    queries = 0
    collides = up < -BELOW
    rows = np.flatnonzero(~collides & ~(lo > ABOVE))
    if len(rows):
        collides[rows] = collides_parallel(twin, grid.q(rows), workers, bar)
        queries += len(rows)
    out = np.full(S, -np.inf)
    free = ~collides
    out[free] = dmax
    rows = np.flatnonzero(free & (lo < dmax + ABOVE))
    if len(rows):
        # lower bounds per query: the plane's for the turning ones, the field's (per body) for the rest
        cell_of = np.full(S, -1, dtype=np.int64)
        cell_of[s_cells] = np.arange(len(s_cells))
        lower = np.empty((len(rows), len(clear.queries)))
        lower[:, turns] = L_plane[rows % P][:, turns]
        c = cell_of[rows]
        names = [b.name for b in fixed]
        held_lower = cells.held()[0]
        for k in others:
            name, (_, _, la, lb, _) = clear.names[k], clear.queries[k]
            if name == "self":        # the base against a link: the least over the base's solids
                cols = [o for o, b in enumerate(fixed) if b.name.startswith("base solid")]
                src = cells.lower[:, cols].min(axis=1) if cols else np.full(len(s_cells), np.inf)
            elif name.startswith("held:"):
                src = held_lower[:, names.index(name[5:])]
            else:
                src = cells.lower[:, names.index(name)]
            lower[:, k] = np.where(c >= 0, src[np.maximum(c, 0)], dmax + SLACK)
        out[rows] = clear(grid.q(rows), dmax, lower=lower, bound_only=pairs.thin)
        queries += len(rows)
    return collides, out, queries
