"""Clearance queries: the smallest signed distance over a twin's checked pairs, by fresh
closest-point queries, skipping the queries that known lower bounds already decide (the table
builder bounds them in numpy: :mod:`armtwin.rl.pairs`, :mod:`armtwin.rl.field`).
"""

from __future__ import annotations

import numpy as np

from ._bullet import pb
from .scene import GROUND_NAME

#: what a clearance reads where PyBullet's is positive but a bound the caller trusts instead is
#: not: above 0 (not a touch), too small to prove anything
NOT_A_TOUCH = 1e-12


class Clearance:
    """Smallest signed distance (m) over a twin's checked pairs, by fresh closest-point queries.

    ``self_pairs``: include link-link pairs; ``obstacles``: include the scene's bodies (and the
    held object against them); ``ground``: the ground among them. Distances at or above ``dmax``
    read as ``dmax``. ``queries`` (bodies, links, excluded links) and ``names`` (the body's
    name, ``"held:"`` + it, or ``"self"``) list the pairs asked about, in order.
    """

    def __init__(self, twin, *, self_pairs: bool = True, obstacles: bool = True, ground: bool = True):
        self.twin = twin
        allowed = twin.allowed_pairs
        self.queries = []   # (bodyA, bodyB, linkA, linkB, excluded links of A)
        self.names = []     # per query: the obstacle's name, "held:" + its name, or "self"
        bodies = [(name, bid) for name, bid in twin.obstacle_ids.items() if name != GROUND_NAME or ground] \
            if obstacles else []
        for name, bid in bodies:
            skip = {twin.link_index[l] for l in twin.link_index if tuple(sorted((l, name))) in allowed}
            self.queries.append((twin.robot_id, bid, None, None, skip))
            self.names.append(name)
        if self_pairs:
            for a, b in twin.checked_pairs:
                if a in twin.link_index and b in twin.link_index:
                    self.queries.append((twin.robot_id, twin.robot_id, twin.link_index[a], twin.link_index[b], set()))
                    self.names.append("self")
        #: the scene's closed meshes are solids: PyBullet measures to their surfaces only
        self.solid = bool(bodies) and bool(twin.solids)
        self.held = bool(bodies) and twin.held_radius is not None
        if self.held:   # the held object against the same bodies (it never touches the arm)
            for name, bid in bodies:
                self.queries.append((twin.held_id, bid, None, None, set()))
                self.names.append("held:" + name)

    def __call__(self, Q, dmax, lower=None, bound_only=None) -> np.ndarray:
        """Clearance (capped at ``dmax``: one value, or one per state) at joint states Q (N, 3).
        ``lower`` (N, n_queries): known lower bounds of each query's distance; a query whose
        bound is at least the best distance so far is skipped. ``bound_only`` (n_queries,) bool
        (with ``lower``): queries whose PyBullet distance jumps with the pose (a primitive thinner
        than twice the collision margin, :func:`armtwin.twin.rounding.pybullet_half`): their
        bound is read instead where it is positive; else PyBullet tells a touch (its distance
        <= 0) from :data:`NOT_A_TOUCH`."""
        twin, c = self.twin, self.twin.client
        out = np.array(np.broadcast_to(np.asarray(dmax, dtype=float), (len(Q),)))
        bounds = None if lower is None else np.asarray(lower, dtype=float)
        mv, rid = twin.movable, twin.robot_id
        closest = pb.getClosestPoints
        Q = np.asarray(Q, dtype=float)
        todo = np.arange(len(Q)) if bounds is None else np.flatnonzero(~np.all(bounds >= out[:, None], axis=1))
        rows = bounds[todo].tolist() if bounds is not None else None
        # inside a solid mesh the clearance is negative (at most the depth the twin proves)
        inside = twin.solid_depth(Q[todo]).tolist() if self.solid and len(todo) else None
        only = None if bound_only is None else [bool(v) for v in bound_only]
        for n, i in enumerate(todo.tolist()):
            q = Q[i].tolist()
            if self.held:
                twin.set_q_unchecked(q)
            else:
                pb.resetJointStatesMultiDof(rid, mv, [[q[0]], [q[1]], [q[2]]], physicsClientId=c)
            best = out[i] if inside is None else min(out[i], inside[n])
            bound = rows[n] if rows is not None else None
            for k, (a, b, la, lb, skip) in enumerate(self.queries):
                if bound is not None and bound[k] >= best:
                    continue
                thin = only is not None and only[k]
                if thin and bound is not None and bound[k] > 0.0:
                    best = bound[k]
                    continue
                if la is None:
                    pts = closest(a, b, best, physicsClientId=c)
                else:
                    pts = closest(a, b, best, la, lb, physicsClientId=c)
                d = min((pt[8] for pt in pts if pt[3] not in skip), default=best)
                if thin and d > 0.0:
                    d = NOT_A_TOUCH
                best = min(best, d)
            out[i] = best
        return out
