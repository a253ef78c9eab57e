"""Bounds on the signed distance between convex solids, in numpy (no PyBullet).

A :class:`Solids` holds n boxes, cylinders or spheres of one kind in world poses. For n pairs of
solids :func:`bounds` gives

- ``lower``, a lower bound on PyBullet's distance (meaningful where positive): along any unit
  direction ``g`` the two are at least ``min_{a in A} g.a - max_{b in B} g.b`` apart (support
  functions); the bound is the best over a few candidate directions (between the centres, the
  solids' face normals and axes, their cross products, and the directions of an alternating
  projection between the two);
- ``upper``, an upper bound on PyBullet's signed distance (negative: minus a penetration depth):
  the signed distance of any point of the one to the other (a point of A inside B at depth d needs
  A moved by at least d to separate), the smallest over candidate points.

Both are taken for the shapes PyBullet uses: it sees a box or cylinder as the primitive shrunk by
its collision margin and swept by a ball of that radius
(:data:`~armtwin.twin.geometry.COLLISION_MARGIN`, confirmed by
:func:`~armtwin.twin.geometry.check_margins`), a sphere as itself. A decision "PyBullet's
distance >= m" is certain where ``lower >= m + ABOVE`` and "< m" where ``upper < m - BELOW``;
the table builder asks PyBullet only in between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a lower bound this far above a threshold decides "at least" (the kinematic model agrees with
#: PyBullet's link poses to ~1e-7 m)
ABOVE = 1e-5
#: an upper bound this far below a threshold decides "below" (PyBullet's distances between
#: cylinders run up to 3e-4 m long of the exact distance of its own shapes)
BELOW = 1e-3
_EPS = 1e-12
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Solids:
    """n solids of one ``kind``: centres ``c`` (n, 3), orientations ``R`` (n, 3, 3) (columns:
    the local axes) and half sizes ``half`` (n, 3): a box's half extents, a cylinder's
    (radius, radius, half length) along its local z, a sphere's (r, r, r). PyBullet rounds boxes
    and cylinders by ``margin``. ``at_origin``: solids at the origin, axis-aligned (``c`` zero
    and ``R`` the identity, one row; ``half`` one row for all, or one per pair)."""

    kind: str
    c: np.ndarray
    R: np.ndarray
    half: np.ndarray
    margin: float = 0.0
    at_origin: bool = False

    def __len__(self) -> int:
        return len(self.c)

    def take(self, idx) -> "Solids":
        if self.at_origin:
            return self if len(self.half) == 1 else Solids(self.kind, self.c, self.R, self.half[idx], self.margin, True)
        return Solids(self.kind, self.c[idx], self.R[idx], self.half[idx], self.margin)

    def core(self) -> "Solids":
        """The solid shrunk by its margin (PyBullet's core; a sphere is its own)."""
        if self.margin == 0.0:
            return self
        return Solids(self.kind, self.c, self.R, np.maximum(self.half - self.margin, 0.0), 0.0, self.at_origin)


def solids(kind: str, c, R, half, margin: float = 0.0) -> Solids:
    """Broadcast the pose and size arrays of n solids of one kind."""
    c = np.asarray(c, dtype=float).reshape(-1, 3)
    n = len(c)
    R = np.broadcast_to(np.asarray(R, dtype=float), (n, 3, 3))
    half = np.broadcast_to(np.asarray(half, dtype=float), (n, 3))
    return Solids(kind, c, R, half, 0.0 if kind == "sphere" else float(margin))


def in_frame_of(A: Solids, B: Solids) -> tuple[Solids, Solids]:
    """A expressed in the frame of B (B's one solid, or B's solid of the same row), and B at the
    origin: distances do not change, and B's side of every formula becomes trivial."""
    if len(B) == 1:
        c0, R0 = B.c[0], B.R[0]
        Al = Solids(A.kind, np.einsum("nj,ji->ni", A.c - c0, R0), R0.T @ A.R, A.half, A.margin)
        return Al, Solids(B.kind, np.zeros((1, 3)), np.eye(3)[None], B.half[:1], B.margin, True)
    Al = Solids(A.kind, np.einsum("nji,nj->ni", B.R, A.c - B.c), np.matmul(B.R.transpose(0, 2, 1), A.R), A.half, A.margin)
    return Al, Solids(B.kind, np.zeros((1, 3)), np.eye(3)[None], np.ascontiguousarray(B.half), B.margin, True)


def _dot(a, b):
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _cross(a, b):
    """Row-wise cross products of (n, 3) arrays (np.cross is slow on narrow rows)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _norm(v):
    return np.sqrt(_dot(v, v))


def _max_cols(q):
    """Row maxima of a narrow (n, k) array (numpy's axis-1 reductions are slow on narrow rows)."""
    out = q[:, 0]
    for k in range(1, q.shape[1]):
        out = np.maximum(out, q[:, k])
    return out


def _local(S: Solids, x):
    return x - S.c if S.at_origin else np.einsum("nji,nj->ni", S.R, x - S.c)


def _world(S: Solids, v):
    return v + S.c if S.at_origin else np.einsum("nij,nj->ni", S.R, v) + S.c


def _axis(S: Solids) -> np.ndarray:
    """A cylinder's axis (n, 3)."""
    return np.broadcast_to(_Z, S.c.shape) if S.at_origin else S.R[:, :, 2]


def signed_distance(S: Solids, x) -> np.ndarray:
    """(n,) signed distance of points x (n, 3) to the solids (negative inside)."""
    if S.kind == "sphere":
        return _norm(x - S.c) - S.half[:, 0]
    if S.kind == "box":
        q = np.abs(_local(S, x)) - S.half
        return _norm(np.maximum(q, 0.0)) + np.minimum(_max_cols(q), 0.0)
    d = x - S.c
    a = d[:, 2] if S.at_origin else _dot(d, _axis(S))
    qr = np.sqrt(np.maximum(_dot(d, d) - a * a, 0.0)) - S.half[:, 0]
    qa = np.abs(a) - S.half[:, 2]
    pr, pa = np.maximum(qr, 0.0), np.maximum(qa, 0.0)
    return np.sqrt(pr * pr + pa * pa) + np.minimum(np.maximum(qr, qa), 0.0)


def nearest(S: Solids, x) -> np.ndarray:
    """(n, 3) the point of each solid nearest to x (x itself inside)."""
    if S.kind == "sphere":
        d = x - S.c
        return S.c + d * np.minimum(1.0, S.half[:, 0] / np.maximum(_norm(d), _EPS))[:, None]
    if S.kind == "box":
        return _world(S, np.clip(_local(S, x), -S.half, S.half))
    u = _axis(S)
    d = x - S.c
    a = _dot(d, u)
    w = d - a[:, None] * u
    s = np.minimum(1.0, S.half[:, 0] / np.maximum(_norm(w), _EPS))
    return S.c + np.clip(a, -S.half[:, 2], S.half[:, 2])[:, None] * u + w * s[:, None]


def support(S: Solids, v) -> np.ndarray:
    """(n, 3) the point of each solid farthest along the unit directions v (n, 3)."""
    if S.kind == "sphere":
        return S.c + S.half[:, :1] * v
    if S.kind == "box":
        vl = v if S.at_origin else np.einsum("nji,nj->ni", S.R, v)
        return _world(S, np.where(vl >= 0.0, S.half, -S.half))
    u = _axis(S)
    a = _dot(v, u)
    w = v - a[:, None] * u
    rho = _norm(w)
    radial = np.where(rho > 1e-6, S.half[:, 0] / np.maximum(rho, _EPS), 0.0)   # along the axis: the cap's centre
    return S.c + np.where(a >= 0.0, S.half[:, 2], -S.half[:, 2])[:, None] * u + w * radial[:, None]


def support_value(S: Solids, v) -> np.ndarray:
    """(n,) max over each solid of v . x for unit directions v (n, 3)."""
    cv = 0.0 if S.at_origin else _dot(S.c, v)
    if S.kind == "sphere":
        return cv + S.half[:, 0]
    if S.kind == "box":
        vl = np.abs(v if S.at_origin else np.einsum("nji,nj->ni", S.R, v))
        return cv + _dot(vl, np.broadcast_to(S.half, vl.shape))
    a = np.abs(v[:, 2] if S.at_origin else _dot(v, _axis(S)))
    return cv + a * S.half[:, 2] + S.half[:, 0] * np.sqrt(np.maximum(1.0 - a * a, 0.0))


def inscribed(S: Solids) -> np.ndarray:
    """(n,) radius of the largest ball about each centre inside the solid."""
    if S.kind == "box":
        return np.minimum(np.minimum(S.half[:, 0], S.half[:, 1]), S.half[:, 2])
    return np.minimum(S.half[:, 0], S.half[:, 2])


def _unit(v, fallback) -> np.ndarray:
    n = _norm(v)[:, None]
    return np.where(n > _EPS, v / np.maximum(n, _EPS), fallback)


def _axes(S: Solids, toward, n: int):
    """Candidate separating directions from one solid: face normals (box), axis and radial
    direction toward ``toward`` (cylinder)."""
    R = np.broadcast_to(np.eye(3), (n, 3, 3)) if S.at_origin else S.R
    if S.kind == "box":
        return [R[:, :, k] for k in range(3)]
    if S.kind == "cylinder":
        u = R[:, :, 2]
        d = toward - S.c
        return [u, _unit(d - _dot(d, u)[:, None] * u, u)]
    return []


def _gap(A: Solids, B: Solids, g) -> np.ndarray:
    """How far A lies beyond B along g (unit, pointing from B to A)."""
    return -support_value(A, -g) - support_value(B, g)


def _settled(lower, upper, thresholds) -> np.ndarray:
    done = np.ones(len(lower), dtype=bool)
    for m in thresholds:
        done &= (lower >= m + ABOVE) | (upper < m - BELOW)
    return done


def _line_min(f, n: int, samples: int, rounds: int = 3):
    """Minimise f(t) (n,) over t in [-1, 1] for n convex functions at once: a grid of samples,
    then finer grids about the best one. Returns (t (n,), f(t) (n,))."""
    t_best, f_best = np.full(n, -1.0), f(np.full(n, -1.0))
    for t in np.linspace(-1.0, 1.0, samples)[1:]:
        v = f(np.full(n, t))
        better = v < f_best
        t_best, f_best = np.where(better, t, t_best), np.where(better, v, f_best)
    width = 2.0 / (samples - 1)
    for _ in range(rounds):
        for off in (-0.5, 0.5):
            t = np.clip(t_best + off * width, -1.0, 1.0)
            v = f(t)
            better = v < f_best
            t_best, f_best = np.where(better, t, t_best), np.where(better, v, f_best)
        width *= 0.5
    return t_best, f_best


def _overlap(a: Solids, b: Solids) -> np.ndarray:
    """A cheap upper bound of the signed distance of two cores (deep overlaps): balls about
    points inside a (a box's centre and corners, a cylinder's axis) against b."""
    if a.kind == "cylinder":
        u = _axis(a)
        out = np.full(len(a), np.inf)
        for t in np.linspace(-1.0, 1.0, 9):
            r_in = np.minimum(a.half[:, 0], a.half[:, 2] * (1.0 - abs(t)))
            out = np.minimum(out, signed_distance(b, a.c + (t * a.half[:, 2])[:, None] * u) - r_in)
        return out
    out = signed_distance(b, a.c) - inscribed(a)
    for corner in np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float):
        out = np.minimum(out, signed_distance(b, _world(a, a.half * corner)))
    return out


def coarse_bounds(A: Solids, B: Solids) -> tuple[np.ndarray, np.ndarray]:
    """Cheap (lower, upper): separating planes along the centres' direction and the solids'
    axes, points deep in an overlap and the support points along those directions."""
    if B.kind == "sphere" or A.kind == "sphere":
        return bounds(A, B)
    a, b, m = A.core(), B.core(), A.margin + B.margin
    n = len(A)
    ctr = _unit(A.c - B.c, _Z)
    lower = np.full(n, -np.inf)
    upper = np.asarray(_overlap(a, b), dtype=float) - m
    for g in [ctr] + _axes(B, A.c, n) + _axes(A, B.c, n):
        g = g * np.where(_dot(g, ctr) < 0.0, -1.0, 1.0)[:, None]
        lower = np.maximum(lower, _gap(a, b, g) - m)
        upper = np.minimum(upper, signed_distance(b, support(a, -g)) - m)
    return lower, upper


def bounds(A: Solids, B: Solids, thresholds=None, iterations: int = 4, refine: int = 3,
           line_samples: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) for n pairs (see the module docstring). With ``thresholds`` the costly
    candidates are tried only for the pairs the cheap ones leave open at some threshold.

    The upper bound uses that for any point x the signed distance of A and B is at most
    ``sd_A(x) + sd_B(x)`` (a ball about x inside one reaches the other, or two balls about x
    inside both must be moved apart by the sum of their radii)."""
    if B.kind == "sphere" or A.kind == "sphere":
        if A.kind == "sphere":
            A, B = B, A
        d = signed_distance(A.core(), B.c) - B.half[:, 0] - A.margin
        return d, d
    a, b, m = A.core(), B.core(), A.margin + B.margin
    n = len(A)
    ctr = _unit(A.c - B.c, _Z)
    axes_a, axes_b = _axes(A, B.c, n), _axes(B, A.c, n)
    lower = np.full(n, -np.inf)
    for g in [ctr] + axes_b + axes_a:        # cheap: separating planes only
        g = g * np.where(_dot(g, ctr) < 0.0, -1.0, 1.0)[:, None]
        lower = np.maximum(lower, _gap(a, b, g) - m)
    if thresholds is not None:               # far pairs, and clear overlaps, are done
        upper = np.full(n, np.inf)
        near = np.flatnonzero(lower < max(thresholds) + ABOVE)
        if len(near):
            upper[near] = _overlap(a.take(near), b.take(near)) - m
            todo = near[upper[near] >= -BELOW]
            if len(todo):
                lo, up = bounds(A.take(todo), B.take(todo), None, iterations, refine, line_samples)
                lower[todo] = np.maximum(lower[todo], lo)
                upper[todo] = np.minimum(upper[todo], up)
        return lower, upper
    full = _full_bounds(A, B, a, b, m, ctr, axes_a, axes_b, lower, iterations, refine, line_samples)
    return full[0], full[1]


def separating_direction(A: Solids, B: Solids) -> np.ndarray:
    """(n, 3) the unit direction (from B towards A) of the best separating plane :func:`bounds`
    finds for each pair (its lower bound is the gap along it)."""
    n = len(A)
    if A.kind == "sphere" and B.kind == "sphere":
        return _unit(A.c - B.c, _Z)
    if A.kind == "sphere":
        return -separating_direction(B, A)
    if B.kind == "sphere":
        return _unit(nearest(A.core(), B.c) - B.c, _unit(A.c - B.c, _Z))
    a, b, m = A.core(), B.core(), A.margin + B.margin
    ctr = _unit(A.c - B.c, _Z)
    axes_a, axes_b = _axes(A, B.c, n), _axes(B, A.c, n)
    lower = np.full(n, -np.inf)
    for g in [ctr] + axes_b + axes_a:
        g = g * np.where(_dot(g, ctr) < 0.0, -1.0, 1.0)[:, None]
        lower = np.maximum(lower, _gap(a, b, g) - m)
    return _full_bounds(A, B, a, b, m, ctr, axes_a, axes_b, lower, 4, 3, 9)[2]


def _full_bounds(A, B, a, b, m, ctr, axes_a, axes_b, lower, iterations, refine, line_samples):
    """:func:`bounds`' costly candidates: (lower, upper, the best separating direction)."""
    n = len(A)

    def through(x):
        return signed_distance(a, x) + signed_distance(b, x) - m

    def along(g, lower, upper):
        g = g * np.where(_dot(g, ctr) < 0.0, -1.0, 1.0)[:, None]
        gap = _gap(a, b, g) - m
        pa, pb = support(a, -g), support(b, g)
        upper = np.minimum(upper, np.minimum(signed_distance(b, pa) - m, through(0.5 * (pa + pb))))
        return np.maximum(lower, gap), upper, gap, g

    upper = np.minimum(signed_distance(b, A.c) - inscribed(a), signed_distance(a, B.c) - inscribed(b)) - m
    xa = A.c
    for _ in range(iterations):      # alternating projection between the cores
        xb = nearest(b, xa)
        xa = nearest(a, xb)
        upper = np.minimum(upper, through(0.5 * (xa + xb)))
        lower = np.maximum(lower, _gap(a, b, _unit(xa - xb, ctr)) - m)
    best, g_best = lower.copy(), _unit(xa - nearest(b, xa), ctr)
    for g in [_unit(_cross(u, v), ctr) for u in axes_a[:3] for v in axes_b[:3]] + [ctr] + axes_b + axes_a:
        lower, upper, gap, g = along(g, lower, upper)
        better = gap > best
        best = np.where(better, gap, best)
        g_best = np.where(better[:, None], g, g_best)
    # points near both: the point of A nearest B's centre, and for a cylinder the line of its
    # side facing B along the best direction and its axis, sampled (the side of a long rod
    # parallel to a face is where alternating projections crawl)
    upper = np.minimum(upper, through(nearest(a, B.c)))
    if A.kind == "cylinder":
        u = _axis(a)
        side = a.c + a.half[:, :1] * _unit(-g_best + _dot(g_best, u)[:, None] * u, np.zeros(3))
        t_best, d_best = _line_min(lambda t: signed_distance(b, side + (t * a.half[:, 2])[:, None] * u),
                                   n, line_samples)
        upper = np.minimum(upper, d_best - m)
        t_axis, d_axis = _line_min(lambda t: through(a.c + (t * a.half[:, 2])[:, None] * u), n, line_samples)
        upper = np.minimum(upper, d_axis)
        xa = side + (t_best * a.half[:, 2])[:, None] * u
    else:
        xa = support(a, -g_best)            # polish from the best direction's support point
    for _ in range(refine):
        xb = nearest(b, xa)
        xa = nearest(a, xb)
        upper = np.minimum(upper, through(0.5 * (xa + xb)))
        g = _unit(xa - xb, ctr)
        gap = _gap(a, b, g) - m
        lower = np.maximum(lower, gap)
        better = gap > best
        best = np.where(better, gap, best)
        g_best = np.where(better[:, None], g, g_best)
    return lower, upper, g_best


def hull_clear(A0: Solids, A1: Solids, B: Solids, need) -> np.ndarray:
    """(n,) bool: a plane keeps both poses ``A0`` and ``A1`` of the same solids (row by row)
    more than ``need`` (n,) beyond B, so it keeps their convex hull that far from B (a lower
    bound of the hull's distance, from separating planes). The directions are tried in stages,
    each on the rows the previous ones left: between the centres, B's axes and from each one's
    centre to the other's nearest point (exact for a sphere on either side); the cross products
    of each pose's axes with B's (edge against edge); the best separating direction of each pose
    (:func:`separating_direction`) and their mean."""
    a0, a1, b, m = A0.core(), A1.core(), B.core(), A0.margin + B.margin
    n = len(A0)
    ok = np.zeros(n, dtype=bool)
    need = np.broadcast_to(np.asarray(need, dtype=float), (n,))

    def stage1(A0, A1, a0, a1, b, B, mid, ctr):
        return [ctr] + _axes(B, mid, len(ctr)) + [_unit(nearest(a, B.c) - B.c, ctr) for a in (a0, a1)] + \
               [_unit(A.c - nearest(b, A.c), ctr) for A in (A0, A1)]

    def stage2(A0, A1, a0, a1, b, B, mid, ctr):
        axes_b = _axes(B, mid, len(ctr))[:3]
        return [_unit(_cross(u, v), ctr) for A in (A0, A1) for u in _axes(A, B.c, len(ctr))[:3] for v in axes_b] + \
               _axes(A0, B.c, len(ctr))

    def stage3(A0, A1, a0, a1, b, B, mid, ctr):
        close = [separating_direction(A, B) for A in (A0, A1)]
        return close + [_unit(close[0] + close[1], ctr)]

    one = len(B.half) == 1 if B.at_origin else len(B) == 1          # one solid for every row
    for stage in (stage1, stage2, stage3):
        rows = np.flatnonzero(~ok)
        r = len(rows)
        if r == 0:
            break
        sub = [S.take(rows) for S in (A0, A1, a0, a1)]
        bs, Bs = (b, B) if one else (b.take(rows), B.take(rows))
        mid = 0.5 * (sub[0].c + sub[1].c)
        ctr = _unit(mid - (np.broadcast_to(Bs.c, mid.shape)), _Z)
        dirs = stage(sub[0], sub[1], sub[2], sub[3], bs, Bs, mid, ctr)
        k = len(dirs)
        if k == 0:                            # (two spheres have no axes)
            continue
        idx = np.tile(np.arange(r), k)        # every direction of the stage in one pass
        g = np.concatenate(dirs)
        g = g * np.where(_dot(g, ctr[idx]) < 0.0, -1.0, 1.0)[:, None]
        bk = bs if one else bs.take(idx)
        gap = np.minimum(_gap(sub[2].take(idx), bk, g), _gap(sub[3].take(idx), bk, g)) - m
        best = gap.reshape(k, r).max(axis=0)
        ok[rows[best > need[rows]]] = True
    return ok


def axis_gap(A: Solids, B: Solids, u) -> np.ndarray:
    """(n,) how far A lies beyond B along the unit directions ``u`` (n, 3) or against them,
    whichever is larger (their margins taken off): a separating plane across ``u``."""
    a, b, m = A.core(), B.core(), A.margin + B.margin
    u = np.asarray(u, dtype=float)
    return np.maximum(_gap(a, b, u), _gap(a, b, -u)) - m
