"""Closed triangle meshes as solids (numpy only, no PyBullet).

PyBullet sees a mesh obstacle as a surface: its closest-point and contact queries find a link
that crosses or touches the triangles, never one wholly inside them. A *closed* mesh (every
edge shared by exactly two faces: watertight and manifold) bounds a solid, so the twin adds an
inside test: a link whose collision shape has its centre inside the solid collides (a shape
partly inside crosses the surface, which PyBullet reports). An open mesh (a sheet, a shell with
a hole) bounds nothing and stays a surface.

:func:`mesh_topology` says which a mesh is; :class:`SolidMesh` answers "is this point inside"
by the parity of the triangles a vertical ray from the point crosses. Ties (the ray through an
edge or a vertex) are broken as if the point were moved by an infinitesimal ``(e, e^2, 0)``,
with each edge's side computed once from its two endpoints in a fixed order, so the two faces
sharing an edge always agree and the count is exact for a closed mesh, whatever its
orientation. A grid over the mesh's footprint limits each point to the few faces above its cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: at most this many (cell, face) entries in the footprint grid per face (on average)
_CELL_ENTRIES_PER_FACE = 16
#: points tested against their candidate faces in blocks of this many (point, face) pairs
_BLOCK = 1 << 18


@dataclass(frozen=True)
class Topology:
    """What a triangle mesh bounds: ``closed`` when every edge (vertices merged where their
    coordinates are equal) belongs to exactly two faces; else the count of ``open_edges`` (one
    face) and ``nonmanifold_edges`` (three or more)."""

    closed: bool
    faces: int
    open_edges: int
    nonmanifold_edges: int

    def describe(self) -> str:
        if self.closed:
            return f"closed mesh of {self.faces} faces: a solid (a link inside it collides)"
        parts = []
        if self.open_edges:
            parts.append(f"{self.open_edges} open edges")
        if self.nonmanifold_edges:
            parts.append(f"{self.nonmanifold_edges} edges shared by 3 or more faces")
        return (f"open mesh of {self.faces} faces ({', '.join(parts) or 'no faces'}): a surface (only a link that "
                "crosses or touches its faces collides)")


def merge_vertices(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Vertices with equal coordinates merged (an STL file repeats every shared vertex) and the
    faces that use two equal vertices dropped: ``(vertices (V', 3), faces (F', 3))``."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    return uniq, f[keep]


def mesh_topology(vertices, faces) -> Topology:
    """Whether the mesh is closed (see :class:`Topology`)."""
    _, f = merge_vertices(vertices, faces)
    if len(f) == 0:
        return Topology(False, 0, 0, 0)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    open_edges = int(np.count_nonzero(counts == 1))
    nonmanifold = int(np.count_nonzero(counts > 2))
    return Topology(open_edges == 0 and nonmanifold == 0 and len(f) >= 4, len(f), open_edges, nonmanifold)


class SolidMesh:
    """The solid a closed mesh bounds, for inside tests of points (world frame, m).

    ``vertices`` (V, 3) and ``faces`` (F, 3) as placed in the world; the mesh must be closed
    (:func:`mesh_topology`), else the parity means nothing and ``ValueError`` is raised.
    """

    def __init__(self, vertices, faces):
        v, f = merge_vertices(vertices, faces)
        topo = mesh_topology(v, f)
        if not topo.closed:
            raise ValueError(f"a solid needs a closed mesh; got an {topo.describe()}")
        self.vertices, self.faces = v, f
        self.lo, self.hi = v.min(axis=0), v.max(axis=0)
        self._grid()

    def _grid(self) -> None:
        """Faces binned by their footprint (the xy box, widened a hair so that a point on a
        cell's border finds every face that may hold it)."""
        v, f = self.vertices, self.faces
        xy = v[f][:, :, :2]                                      # (F, 3, 2)
        span = np.maximum(self.hi[:2] - self.lo[:2], 1e-12)
        pad = 1e-9 * float(span.max())
        f_lo, f_hi = xy.min(axis=1) - pad, xy.max(axis=1) + pad
        n = int(np.clip(np.ceil(np.sqrt(len(f))), 1, 1024))
        while True:
            cell = span / n
            i_lo = np.clip(np.floor((f_lo - self.lo[:2]) / cell), 0, n - 1).astype(np.int64)
            i_hi = np.clip(np.floor((f_hi - self.lo[:2]) / cell), 0, n - 1).astype(np.int64)
            sizes = (i_hi[:, 0] - i_lo[:, 0] + 1) * (i_hi[:, 1] - i_lo[:, 1] + 1)
            if n == 1 or sizes.sum() <= _CELL_ENTRIES_PER_FACE * len(f) + 4096:
                break
            n = max(1, n // 2)
        owner = np.repeat(np.arange(len(f)), sizes)
        k = np.arange(len(owner)) - np.repeat(np.cumsum(sizes) - sizes, sizes)   # rank within its face
        width = (i_hi[:, 0] - i_lo[:, 0] + 1)[owner]
        cx = i_lo[owner, 0] + k % width
        cy = i_lo[owner, 1] + k // width
        cells = cx * n + cy
        order = np.argsort(cells, kind="stable")
        self._n, self._cell = n, span / n
        self._face_of = owner[order]
        self._start = np.searchsorted(cells[order], np.arange(n * n + 1))

    def contains(self, points) -> np.ndarray:
        """(N,) bool: which points (N, 3) lie inside the solid (a point on the surface may read
        either way)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        near = np.flatnonzero(np.all(p >= self.lo, axis=1) & np.all(p <= self.hi, axis=1))
        if len(near) == 0:
            return out
        ij = np.clip(np.floor((p[near, :2] - self.lo[:2]) / self._cell), 0, self._n - 1).astype(np.int64)
        c = ij[:, 0] * self._n + ij[:, 1]
        a, b = self._start[c], self._start[c + 1]
        count = b - a
        total = int(count.sum())
        if total == 0:
            return out
        point = np.repeat(near, count)
        slot = np.arange(total) - np.repeat(np.cumsum(count) - count, count) + np.repeat(a, count)
        face = self._face_of[slot]
        crossings = np.zeros(len(p), dtype=np.int64)
        for s in range(0, total, _BLOCK):
            hit = self._crosses(p[point[s:s + _BLOCK]], face[s:s + _BLOCK])
            crossings += np.bincount(point[s:s + _BLOCK][hit], minlength=len(p))
        out[near] = (crossings[near] % 2) == 1
        return out

    def _crosses(self, p, face) -> np.ndarray:
        """(n,) bool: whether the upward ray from each point p (n, 3) crosses its face (n,)."""
        v, idx = self.vertices, self.faces[face]
        # each edge's side of the point, from its endpoints in index order: both faces of an edge
        # compute the same number (negated when they run it the other way)
        sides = []
        for u, w in ((0, 1), (1, 2), (2, 0)):
            iu, iw = idx[:, u], idx[:, w]
            flip = iu > iw
            a = v[np.where(flip, iw, iu)]
            b = v[np.where(flip, iu, iw)]
            ex, ey = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
            e = ex * (p[:, 1] - a[:, 1]) - ey * (p[:, 0] - a[:, 0])
            # on the edge's line: the side of the point moved by (eps, eps^2)
            tie = np.where(ey != 0.0, -np.sign(ey), np.sign(ex))
            s = np.where(e != 0.0, np.sign(e), tie)
            sides.append((np.where(flip, -s, s), np.where(flip, -e, e)))
        (s0, e0), (s1, e1), (s2, e2) = sides
        inside = (s0 != 0) & (s0 == s1) & (s1 == s2)
        # the face's height above the point: barycentric weights are the opposite edges' values
        z = v[idx][:, :, 2]
        wsum = e0 + e1 + e2
        safe = np.where(wsum != 0.0, wsum, 1.0)
        height = (e1 * z[:, 0] + e2 * z[:, 1] + e0 * z[:, 2]) / safe
        flat = wsum == 0.0                  # the ray meets the face at a vertex or edge: use the
        height = np.where(flat, z.max(axis=1), height)   # highest point (a tie either way)
        return inside & (height > p[:, 2])
