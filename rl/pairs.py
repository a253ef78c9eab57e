"""Distance bounds at explicit joint states for every query a clearance asks (numpy only).

A :class:`~armtwin.twin.clearance.Clearance` asks PyBullet one question per pair it checks:
the robot against a scene body (every link not allowed to touch it, the fixed base included),
two links of the arm, or the held object against a body. :class:`PairField` bounds each of
them from the arm's solids (:class:`armtwin.twin.geometry.ArmModel`), so the caller decides
what the bounds decide and hands PyBullet only the rest (with these lower bounds, the
clearance skips the queries they settle). Pairs whose bounding spheres are already ``dmax``
apart cost one subtraction.
"""

from __future__ import annotations

import numpy as np

from armtwin.twin.distance import bounds, coarse_bounds, in_frame_of, signed_distance, solids
from armtwin.twin.geometry import COLLISION_MARGIN

from .field import _row_min


def _circumradius(kind: str, half) -> np.ndarray:
    half = np.asarray(half, dtype=float)
    if kind == "box":
        return np.linalg.norm(half, axis=-1)
    if kind == "cylinder":
        return np.hypot(half[..., 0], half[..., 2])
    return half[..., 0]


class PairField:
    """The queries of ``clear`` (a Clearance on the twin the ``model`` and ``bodies`` come
    from) as pairs of solids (see the module docstring)."""

    def __init__(self, model, clear, bodies):
        self.model = model
        by_name = {b.name: b for b in bodies}
        K = len(model.kinds)
        arm = range(K - 1) if model.held else range(K)
        of_link: dict[int, list] = {}
        for k in arm:
            of_link.setdefault(int(model.solid_link[k]), []).append(("arm", k))
        of_link[-1] = [("base", (b, ex)) for b, ex in zip(model.base, model.base_exact)]
        self.queries = []
        for (_, _, la, lb, skip), name in zip(clear.queries, clear.names):
            if name == "self":
                self.queries.append(("self", [(x, y) for x in of_link.get(la, []) for y in of_link.get(lb, [])]))
            elif name.startswith("held:"):
                self.queries.append(("held", by_name[name[5:]]))
            else:
                body = by_name[name]
                mine = [x for k in arm if int(model.solid_link[k]) not in skip for x in [("arm", k)]]
                self.queries.append(("body", body, mine, -1 not in skip))

    def closest(self, Q, dmax: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Tight bounds of the smallest distance over every query at joint states Q (N, 3),
        refining only the pairs that may be the closest one (below ``dmax``): (lower (N,),
        upper (N,), per-query lower bounds (N, n_queries) for the clearance to skip with, and
        per-query upper bounds)."""
        model = self.model
        Q = np.asarray(Q, dtype=float).reshape(-1, 3)
        N = len(Q)
        pos, rot = model.solid_poses(Q)
        pairs = []                            # (query, A, B, fixed, exact, lower, upper)
        for col, A, B, fixed, exact, base in self._pairs(pos, rot):
            if A is None:                     # the base's exact distance to a body
                lo = np.full(N, base)
                pairs.append((col, None, None, True, True, lo, lo.copy()))
                continue
            pairs.append((col, A, B, fixed, exact, _gap(A, B, fixed), np.full(N, np.inf)))
        best = np.full(N, float(dmax))
        for p in pairs:
            np.minimum(best, p[6], out=best)
        # nearest pairs first: the closest one's upper bound spares the others' refinement
        for k in np.argsort([float(np.median(p[5])) for p in pairs]):
            col, A, B, fixed, exact, lo, up = pairs[k]
            if A is None:
                continue
            rows = np.flatnonzero(lo < best)
            for refine in (coarse_bounds, bounds):
                rows = rows[lo[rows] < best[rows]]
                if len(rows) == 0:
                    break
                l, u = refine(*in_frame_of(A.take(rows), B if fixed else B.take(rows)))
                lo[rows] = np.maximum(lo[rows], l)
                if exact:
                    up[rows] = np.minimum(up[rows], u)
                    best[rows] = np.minimum(best[rows], up[rows])
        L = np.full((N, len(self.queries)), np.inf)
        U = np.full((N, len(self.queries)), np.inf)
        for col, _, _, _, _, lo, up in pairs:
            np.minimum(L[:, col], lo, out=L[:, col])
            np.minimum(U[:, col], up, out=U[:, col])
        return _row_min(L), _row_min(U), L, U

    def _pairs(self, pos, rot):
        """Per query its pairs: (query, A, B, B fixed, the pair's upper bounds hold, base distance)
        — A None for the base's own exact distance to a body."""
        model = self.model

        def moving(k):
            return solids(model.kinds[k], pos[:, k], rot[:, k], model.solid_half[k], COLLISION_MARGIN)

        ex = model.solid_exact
        for col, q in enumerate(self.queries):
            if q[0] == "self":
                for x, y in q[1]:
                    if x[0] == "arm" and y[0] == "arm":
                        yield col, moving(x[1]), moving(y[1]), False, bool(ex[x[1]] and ex[y[1]]), None
                    else:
                        mov, fix = (x, y) if x[0] == "arm" else (y, x)
                        yield col, moving(mov[1]), fix[1][0], True, bool(ex[mov[1]] and fix[1][1]), None
            elif q[0] == "held":
                B, exact = _target(q[1])
                yield col, moving(len(model.kinds) - 1), B, True, exact, None
            else:
                _, body, mine, with_base = q
                B, exact = _target(body)
                for _, k in mine:
                    yield col, moving(k), B, True, bool(exact and ex[k]), None
                if with_base:
                    yield col, None, None, True, True, body.base_distance

    def bounds(self, Q, thresholds, dmax: float, only=None) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (N, n_queries) at joint states Q (N, 3); a lower bound at or above
        ``dmax`` means "at least dmax" (the clearance skips that query). ``only``: the query
        columns wanted (the others read +inf)."""
        model = self.model
        Q = np.asarray(Q, dtype=float).reshape(-1, 3)
        N = len(Q)
        pos, rot = model.solid_poses(Q)
        lower = np.full((N, len(self.queries)), np.inf)
        upper = np.full((N, len(self.queries)), np.inf)

        def moving(k):
            return solids(model.kinds[k], pos[:, k], rot[:, k], model.solid_half[k], COLLISION_MARGIN)

        def pair(A, B, fixed_B: bool, exact_B: bool = True):
            gap = _gap(A, B, fixed_B)
            lo, up = gap, np.full(N, np.inf)
            near = np.flatnonzero(gap < dmax)
            if len(near):
                lo = gap.copy()
                l, u = bounds(*in_frame_of(A.take(near), B if fixed_B else B.take(near)), thresholds=thresholds)
                lo[near] = np.maximum(l, gap[near])
                if exact_B:
                    up[near] = u
            return lo, up

        ex = model.solid_exact
        for col, q in enumerate(self.queries):
            if only is not None and col not in only:
                continue
            if q[0] == "self":
                todo = []
                for x, y in q[1]:
                    if x[0] == "arm" and y[0] == "arm":
                        todo.append((moving(x[1]), moving(y[1]), False, bool(ex[x[1]] and ex[y[1]])))
                    else:
                        mov, fix = (x, y) if x[0] == "arm" else (y, x)
                        todo.append((moving(mov[1]), fix[1][0], True, bool(ex[mov[1]] and fix[1][1])))
            elif q[0] == "held":
                B, exact = _target(q[1])
                todo = [(moving(len(model.kinds) - 1), B, True, exact)]
            else:
                _, body, mine, with_base = q
                B, exact = _target(body)
                todo = [(moving(k), B, True, bool(exact and ex[k])) for _, k in mine]
                if with_base:
                    lower[:, col] = body.base_distance
                    upper[:, col] = body.base_distance
            for A, B, fixed, exact in todo:
                lo, up = pair(A, B, fixed, exact)
                np.minimum(lower[:, col], lo, out=lower[:, col])
                np.minimum(upper[:, col], up, out=upper[:, col])
        return lower, upper


def _gap(A, B, fixed: bool) -> np.ndarray:
    """A cheap lower bound of the pair's distance: a ball about A's centre against B itself when
    B is fixed (the ground is a huge box), else the two bounding balls."""
    ra = _circumradius(A.kind, A.half[0])
    if fixed:
        return signed_distance(B, A.c) - ra
    return np.linalg.norm(A.c - B.c, axis=1) - ra - _circumradius(B.kind, B.half[0])


def _target(body):
    """A body as a solid and whether its upper bounds hold (a mesh as its axis-aligned box,
    bounding it from below only; a thin primitive by the solid containing PyBullet's shape)."""
    if body.solid is not None:
        return body.solid, bool(body.exact)
    lo, hi = body.aabb
    return solids("box", (lo + hi) / 2, np.eye(3), (hi - lo) / 2), False
