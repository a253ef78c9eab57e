"""Obstacle distances over a grid of joint-1 angles, bounded in numpy (no PyBullet queries).

For an arm with rotational structure (:mod:`armtwin.rl.fill_rotational`) the arm at ``(q1, p)``
is the arm at plane configuration ``p`` turned by ``q1``. :class:`ObstacleField` takes the arm's
solids (:class:`armtwin.twin.geometry.ArmModel`) at a set of plane configurations and a regular
grid of angles, and for every (configuration, angle) cell returns

- nothing, where the rotational prune (:func:`armtwin.rl.prune.near_bins`) proves every solid at
  least ``margin`` from every obstacle;
- else per obstacle a lower bound of the true distance and an upper bound of PyBullet's
  (:func:`armtwin.twin.distance.bounds`), the fixed base included.

The caller decides what the bounds decide and asks PyBullet about the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtwin.twin.distance import bounds, in_frame_of, solids
from armtwin.twin.geometry import rotate_z, rotate_z_frames

from .prune import CylBox, Ring, near_bins, to_cylindrical


@dataclass
class Cells:
    """Bounds at the cells the prune could not clear: configuration ``p`` (n,), angle index
    ``i`` (n,); per obstacle (n, O) lower/upper bounds for the arm (base included) and, with a
    held object, for it (``None`` without)."""

    p: np.ndarray
    i: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    held_lower: np.ndarray | None
    held_upper: np.ndarray | None

    def overall(self) -> tuple[np.ndarray, np.ndarray]:
        """(n,) bounds over every obstacle and the held object."""
        lo, up = _row_min(self.lower), _row_min(self.upper)
        if self.held_lower is not None and self.held_upper is not None:
            lo = np.minimum(lo, _row_min(self.held_lower))
            up = np.minimum(up, _row_min(self.held_upper))
        return lo, up

    def held(self) -> tuple[np.ndarray, np.ndarray]:
        """The held object's (n, O) bounds (+inf without one)."""
        if self.held_lower is None or self.held_upper is None:
            inf = np.full_like(self.lower, np.inf)
            return inf, inf
        return self.held_lower, self.held_upper


def _row_min(a) -> np.ndarray:
    """Row minima of a narrow (n, k) array (+inf for k = 0)."""
    out = np.full(len(a), np.inf)
    for k in range(a.shape[1]):
        np.minimum(out, a[:, k], out=out)
    return out


def _prune_shapes(body, pivot) -> list:
    """How the prune sees a body from joint 1's axis: a sphere or vertical cylinder exactly
    (:class:`Ring`), a box standing upright as a few vertical cylinders covering it, anything
    else by its axis-aligned box (:class:`CylBox`)."""
    S = body.solid

    def ring(x, y, z_lo, z_hi, radius, sphere=False):
        x, y = x - pivot[0], y - pivot[1]
        return Ring(float(np.hypot(x, y)), float(np.arctan2(y, x)), float(radius), float(z_lo), float(z_hi), sphere)

    if S is not None:
        c, R, h = S.c[0], S.R[0], S.half[0]
        upright = abs(abs(R[2, 2]) - 1.0) < 1e-9
        if S.kind == "sphere":
            return [ring(c[0], c[1], c[2], c[2], h[0], sphere=True)]
        if S.kind == "cylinder" and upright:
            return [ring(c[0], c[1], c[2] - h[2], c[2] + h[2], h[0])]
        if S.kind == "box" and upright:      # footprint split into near-squares (at most 4 a side), a disk about each
            n = np.minimum(np.maximum(1, np.round(h[:2] / h[:2].min())), 4).astype(int)
            sub = h[:2] / n
            out = []
            for i in range(n[0]):
                for j in range(n[1]):
                    local = np.array([-h[0] + sub[0] * (2 * i + 1), -h[1] + sub[1] * (2 * j + 1), 0.0])
                    x, y, _ = c + R @ local
                    out.append(ring(x, y, c[2] - h[2], c[2] + h[2], np.hypot(sub[0], sub[1])))
            return out
    return [CylBox.from_aabb(body.aabb[0] - pivot, body.aabb[1] - pivot)]


class ObstacleField:
    """Fixed bodies (``bodies`` like :func:`armtwin.twin.geometry.scene_bodies` gives them, not
    the ground) against the arm's solids (``model``) turned about joint 1's vertical axis.

    ``solids_for``: per body, the indices of the solids it is checked against (default: all of
    them); the turn is about the axis through joint 1's pivot (the model's reference)."""

    def __init__(self, model, bodies, solids_for=None):
        self.model = model
        self.bodies = bodies
        K = len(model.kinds)
        self.solids_for = [np.arange(K) if solids_for is None else np.asarray(solids_for[o], dtype=int)
                           for o in range(len(bodies))]
        self.pivot = np.array([model.point[0][0], model.point[0][1], 0.0])
        self.shapes = [_prune_shapes(b, self.pivot) for b in bodies]
        # a mesh is bounded below by its axis-aligned box and never above (a thin primitive below
        # by the solid containing PyBullet's shape, :func:`armtwin.twin.rounding.pybullet_half`)
        self.targets = [b.solid if b.solid is not None else
                        solids("box", (b.aabb[0] + b.aabb[1]) / 2, np.eye(3), (b.aabb[1] - b.aabb[0]) / 2)
                        for b in bodies]
        self.exact = [b.solid is not None and bool(b.exact) for b in bodies]
        self.base = np.array([b.base_distance for b in bodies], dtype=float)

    def cells(self, plane_q, angles, margin: float, thresholds, keep=None) -> Cells:
        """Bounds at configurations ``plane_q`` (Pc, 3) (joint 1 at the model's reference) turned
        by ``angles`` (nb,), a regular grid relative to that reference; ``keep`` (Pc, nb) bool:
        the cells wanted (default all). The bounds are refined until they decide each of the
        ``thresholds`` (m) where they can; cells the prune clears are at least ``margin`` away."""
        model, O = self.model, len(self.bodies)
        angles = np.asarray(angles, dtype=float)
        Pc, nb = len(plane_q), len(angles)
        step = float(angles[1] - angles[0]) if nb > 1 else 1.0
        K = len(model.kinds)
        keep = np.ones((Pc, nb), dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
        centres = model.fine_centers(plane_q) - self.pivot
        cyl = to_cylindrical(centres)
        keep_t = np.ascontiguousarray(keep.T)                         # (nb, Pc)
        flags = []                                                    # per obstacle: (K, nb, Pc)
        for o in range(O):
            if self.base[o] < margin + 1e-5:     # the fixed base itself is near: every cell
                f = np.broadcast_to(keep_t, (K, nb, Pc)).copy()
            else:
                f = np.zeros((K, nb, Pc), dtype=bool)
                for shape in self.shapes[o]:
                    f |= near_bins(float(angles[0]), step, nb, centres, model.fine_radii, model.fine_solid, K,
                                   shape, margin, cylindrical=cyl)
                f &= keep_t
            unchecked = np.setdiff1d(np.arange(K), self.solids_for[o])
            f[unchecked] = False
            flags.append(f)
        any_cell = np.zeros((nb, Pc), dtype=bool)
        for f in flags:
            any_cell |= f.any(axis=0)
        i, p = np.nonzero(any_cell)
        n = len(p)
        index = np.full(Pc * nb, -1, dtype=np.int64)
        index[p * nb + i] = np.arange(n)
        held = model.held
        lower = np.full((n, O), float(margin))
        upper = np.full((n, O), np.inf)
        held_lower = np.full((n, O), float(margin)) if held else None
        held_upper = np.full((n, O), np.inf) if held else None
        if n:
            pos, rot = model.solid_poses(plane_q)
            for o in range(O):
                lower[:, o] = np.minimum(lower[:, o], self.base[o])
                upper[:, o] = np.minimum(upper[:, o], self.base[o])
                for k in range(K):
                    ik, pk = np.nonzero(flags[o][k])
                    if len(pk) == 0:
                        continue
                    A = solids(model.kinds[k],
                               rotate_z((pos[pk, k] - self.pivot)[:, None, :], angles[ik])[:, 0] + self.pivot,
                               rotate_z_frames(rot[pk, k][:, None], angles[ik])[:, 0], model.solid_half[k],
                               model.solid_margin[k])
                    lo, up = bounds(*in_frame_of(A, self.targets[o]), thresholds=thresholds)
                    if not (self.exact[o] and model.solid_exact[k]):
                        up = np.full(len(pk), np.inf)
                    rows = index[pk * nb + ik]
                    if held_lower is not None and held_upper is not None and k == K - 1:
                        np.minimum.at(held_lower[:, o], rows, lo)
                        np.minimum.at(held_upper[:, o], rows, up)
                    else:
                        np.minimum.at(lower[:, o], rows, lo)
                        np.minimum.at(upper[:, o], rows, up)
        return Cells(p, i, lower, upper, held_lower, held_upper)
