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

from armtwin.twin.distance import (Solids, axis_gap, bounds, coarse_bounds, hull_clear, in_frame_of,
                                   signed_distance, solids)
from armtwin.twin.geometry import POSE_TOL

from .field import _row_min

#: m: the swept test proves a pair apart by more than this: the kinematic model's poses agree
#: with PyBullet's to POSE_TOL, and the solids' models are PyBullet's shapes or contain them
SWEPT_SLACK = 2 * POSE_TOL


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
        #: (n_queries,) bool: the query involves a primitive thinner than twice the margin, whose
        #: PyBullet distance jumps with the pose: a motion proof reads its bounds instead
        self.thin = np.array([self._thin(q) for q in self.queries], dtype=bool)

    def _thin(self, q) -> bool:
        ex = self.model.solid_exact

        def solid_thin(x) -> bool:
            return not bool(ex[x[1]]) if x[0] == "arm" else not bool(x[1][1])

        if q[0] == "self":
            return any(solid_thin(x) or solid_thin(y) for x, y in q[1])
        body = q[1]
        thin_body = body.solid is not None and not body.exact       # (a mesh is bounded by its box)
        if q[0] == "held":
            return thin_body
        return thin_body or any(not bool(ex[k]) for _, k in q[2])

    def closest(self, Q, dmax) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Tight bounds of the smallest distance over every query at joint states Q (N, 3),
        refining only the pairs that may be the closest one (below ``dmax``, one value or one
        per state): (lower (N,),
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
        best = np.array(np.broadcast_to(np.asarray(dmax, dtype=float), (N,)))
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
            return solids(model.kinds[k], pos[:, k], rot[:, k], model.solid_half[k], model.solid_margin[k])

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
            return solids(model.kinds[k], pos[:, k], rot[:, k], model.solid_half[k], model.solid_margin[k])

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


    def swept(self, Qa, Qb, j: int) -> np.ndarray:
        """(n,) bool: the motion from joint states ``Qa`` to ``Qb`` (n, 3; they differ in joint
        ``j`` only) provably keeps every pair of the clearance apart — where the end states are
        free (the pairs that move together, or not at all, keep their distance).

        Along a turn by ``dtheta`` a point at distance ``rho`` from the axis stays within
        ``rho (1 - cos(dtheta / 2))`` (the sagitta) of the chord between its two positions, so a
        moving solid sweeps no farther than that beyond the hull of its two poses; a slide sweeps
        exactly that hull. A plane separating both poses from the other solid by more than the
        sagitta (:func:`armtwin.twin.distance.hull_clear`) proves the pair apart: this proves a
        move that slides along an obstacle or the ground at any clearance, where sampling would
        need samples closer together than the clearance."""
        model = self.model
        Qa = np.asarray(Qa, dtype=float).reshape(-1, 3)
        Qb = np.asarray(Qb, dtype=float).reshape(-1, 3)
        N = len(Qa)
        ok = np.ones(N, dtype=bool)
        if N == 0:
            return ok
        pa, ra = model.solid_poses(Qa)
        pb, rb = model.solid_poses(Qb)
        moves = model.solid_joint >= j
        sag = np.zeros((N, len(model.kinds)))
        axis = None
        if model.revolute[j]:
            # a solid turning about the axis keeps its extent along it: a plane across the axis
            # that separates it at the start separates it all along
            if j == 0:
                axis, pivot = np.broadcast_to(model.omega[0], (N, 3)), np.broadcast_to(model.point[0], (N, 3))
            else:
                R, t = model.motions(Qa)[j - 1]
                axis, pivot = R @ model.omega[j], R @ model.point[j] + t
            # each solid's farthest point from the axis: its centre's distance plus its circumradius
            v = pa - pivot[:, None, :]
            along = np.einsum("nki,ni->nk", v, axis)
            off = np.sqrt(np.maximum(np.einsum("nki,nki->nk", v, v) - along * along, 0.0))
            rho = off + np.array([float(_circumradius(kd, h)) for kd, h in zip(model.kinds, model.solid_half)])[None, :]
            sag = rho * (1.0 - np.cos(0.5 * np.abs(Qb[:, j] - Qa[:, j])))[:, None]

        def at(k, pos, rot, rows):
            return solids(model.kinds[k], pos[rows, k], rot[rows, k], model.solid_half[k], model.solid_margin[k])

        # the pairs the cheap tests leave open, framed in their other solid and grouped by kind
        # and margins: one hull test per group (its cost is mostly per call)
        groups: dict = {}

        def check(k, B, fixed: bool) -> None:
            rows = np.arange(N)
            A0, A1 = at(k, pa, ra, rows), at(k, pb, rb, rows)
            Bt = B if fixed else B(rows)
            s_k = sag[:, k]
            # cheap first: A's bounding ball, its centre anywhere within half the chord of the middle
            ball = _gap(_middle(A0, A1), Bt, fixed) - 0.5 * np.linalg.norm(A1.c - A0.c, axis=1) - s_k
            left = np.flatnonzero(ball <= SWEPT_SLACK)
            if len(left) == 0:
                return
            A0, A1, B2 = A0.take(left), A1.take(left), Bt if fixed else Bt.take(left)
            if axis is not None:
                rest = np.flatnonzero(axis_gap(A0, B2, axis[left]) <= SWEPT_SLACK)
                left, A0, A1 = left[rest], A0.take(rest), A1.take(rest)
                B2 = B2 if fixed else B2.take(rest)
            if len(left):
                a0, a1, b = _frame2(A0, A1, B2)
                key = (a0.kind, a0.margin, b.kind, b.margin)
                groups.setdefault(key, []).append((left, a0, a1, np.broadcast_to(b.half, (len(left), 3)),
                                                   s_k[left] + SWEPT_SLACK))

        for q in self.queries:
            if q[0] == "self":
                for x, y in q[1]:
                    if x[0] == "arm" and y[0] == "arm":
                        if moves[x[1]] == moves[y[1]]:
                            continue            # they move together, or not at all
                        mov, fix = (x[1], y[1]) if moves[x[1]] else (y[1], x[1])
                        check(mov, lambda rows, fix=fix: at(fix, pa, ra, rows), False)
                    else:
                        mov, fix = (x, y) if x[0] == "arm" else (y, x)
                        if moves[mov[1]]:
                            check(mov[1], fix[1][0], True)
            elif q[0] == "held":
                k = len(model.kinds) - 1
                if moves[k]:
                    check(k, _target(q[1])[0], True)
            else:
                B = _target(q[1])[0]
                for _, k in q[2]:
                    if moves[k]:
                        check(k, B, True)
        for (ka, ma, kb, mb), parts in groups.items():
            rows = np.concatenate([part[0] for part in parts])
            a0, a1 = (Solids(ka, np.concatenate([part[i].c for part in parts]), np.concatenate([part[i].R for part in parts]),
                             np.concatenate([np.broadcast_to(part[i].half, (len(part[0]), 3)) for part in parts]), ma)
                      for i in (1, 2))
            b = Solids(kb, np.zeros((1, 3)), np.eye(3)[None], np.concatenate([part[3] for part in parts]), mb, True)
            clear = hull_clear(a0, a1, b, np.concatenate([part[4] for part in parts]))
            ok[rows[~clear]] = False
        return ok


def _middle(A0, A1):
    """The solids A0 at the midpoint of their centres and A1's (a ball about it is all _gap uses)."""
    return type(A0)(A0.kind, 0.5 * (A0.c + A1.c), A0.R, A0.half, A0.margin)


def _frame2(A0, A1, B):
    """A0 and A1 in B's frame (B's one solid, or B's solid of the same row), B at the origin."""
    a0, b = in_frame_of(A0, B)
    a1, _ = in_frame_of(A1, B)
    return a0, a1, b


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
