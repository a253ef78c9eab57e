"""How PyBullet rounds the primitives the table builder bounds, and probes that confirm it.

PyBullet keeps a box or cylinder as its *core* (the primitive shrunk by the collision margin
along each axis) and adds the margin around it: edges and corners are rounded by the margin, a
sphere is exact. :func:`pybullet_half` gives the half sizes the distance bounds
(:mod:`armtwin.twin.distance`) model a primitive by, and says whether that model is PyBullet's
own shape or only contains it (a dimension below twice the margin: see there).

:class:`Prober` puts a small probe sphere around each solid (off its corners, edges and faces)
and compares PyBullet's distances with the model's (:meth:`Prober.fit`): a model PyBullet
undercuts is grown until it bounds PyBullet's distances from below (so an unexpected shape never
refuses a robot: the bounds only get looser and PyBullet decides more states); an exact model
that PyBullet's distances exceed becomes a lower bound only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtwin.errors import ArmtwinError

from ._bullet import pb
from .distance import signed_distance, solids

#: m: a probe's PyBullet distance may fall this far below a solid's model (the lower bounds'
#: slack, :data:`armtwin.twin.distance.ABOVE`) ...
PROBE_BELOW = 1e-5
#: ... and exceed it by this much for the model to count as PyBullet's own shape (its upper
#: bounds then decide collisions; below :data:`armtwin.twin.distance.BELOW`)
PROBE_ABOVE = 5e-4
#: m: how far outside a solid the probes sit, and the probe sphere's radius
PROBE_OFFSET = 2e-3
PROBE_RADIUS = 1e-3


#: m: the collision margin PyBullet gives boxes and cylinders (URDF links and createCollisionShape)
PYBULLET_MARGIN = 1e-3
#: a box thinner than twice the margin gets this fraction of its smallest half extent as margin
THIN_BOX_MARGIN = 0.5


def shape_margin(kind: str, half, margin: float = PYBULLET_MARGIN) -> float:
    """The collision margin of a primitive in the twin: ``margin`` for boxes and cylinders, none
    for spheres (PyBullet's own); a box thinner than twice the margin gets
    :data:`THIN_BOX_MARGIN` of its smallest half extent (:meth:`armtwin.twin.Twin` sets it), so
    PyBullet keeps it a box with rounded edges whose distances are exact. (A thin cylinder keeps
    the margin: with any margin PyBullet's distances to a disc jump by tenths of a millimetre.)"""
    if kind == "sphere":
        return 0.0
    h = float(np.min(np.asarray(half, dtype=float)))
    return THIN_BOX_MARGIN * h if kind == "box" and h < margin else float(margin)


def pybullet_half(kind: str, half, margin: float) -> tuple[np.ndarray, bool]:
    """The half sizes the bounds model a primitive by (rounded by ``margin``), and whether that
    model is PyBullet's own shape (exact) or only contains it.

    A dimension below twice the margin (a 1 mm plate, a 1 mm disc between two links) leaves a
    negative core half size, and Bullet's support mapping then answers with the opposite face
    along that axis: the shape it works with is not the rounded primitive (seen from above a
    1 mm plate is sharp, towards its rim it is cut back). Every point it uses lies within the
    core ``|half - margin|`` swept by the margin, so that solid (at most 2 mm thicker than the
    primitive) bounds PyBullet's distances from below; it gives no upper bound, and the table
    builder asks PyBullet wherever a verdict would rest on one."""
    half = np.asarray(half, dtype=float)
    if kind == "sphere":
        return half, True
    core = half - margin
    if np.all(core >= 0.0):
        return half, True
    return np.abs(core) + margin, False


@dataclass
class Solid:
    """One primitive as the bounds model it: kind, centre, orientation (columns: local axes),
    half sizes (:func:`pybullet_half`), whether the model is PyBullet's own shape, and the
    collision margin it is rounded by."""

    kind: str
    pos: np.ndarray
    R: np.ndarray
    half: np.ndarray
    exact: bool
    margin: float = PYBULLET_MARGIN

    @classmethod
    def of(cls, kind: str, pos, R, half, margin: float = PYBULLET_MARGIN) -> "Solid":
        """A primitive of PyBullet's half sizes ``half`` with its margin (:func:`shape_margin`)."""
        m = shape_margin(kind, half, margin)
        h, exact = pybullet_half(kind, half, m)
        return cls(kind, np.asarray(pos, dtype=float), np.asarray(R, dtype=float), h, exact, m)


def probe_points(kind: str, half, offset: float = PROBE_OFFSET) -> np.ndarray:
    """Points ``offset`` outside a solid in its own frame, off its corners, edges and faces
    (a box: 26; a cylinder: its two rims and its side at 8 angles, and its caps; a sphere: 6)."""
    half = np.asarray(half, dtype=float)
    if kind == "box":
        dirs = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)],
                        dtype=float)
        return dirs * half + offset * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    if kind == "cylinder":
        phi = np.arange(8) * np.pi / 4
        out = []
        for z in (-1.0, 0.0, 1.0):
            d = np.stack([np.cos(phi), np.sin(phi), np.full(8, z)], axis=1)
            rim = np.stack([half[0] * np.cos(phi), half[0] * np.sin(phi), np.full(8, z * half[2])], axis=1)
            out.append(rim + offset * d / np.linalg.norm(d, axis=1, keepdims=True))
        out.append(np.array([[0.0, 0.0, half[2] + offset], [0.0, 0.0, -half[2] - offset]]))
        return np.concatenate(out)
    return np.vstack([np.eye(3), -np.eye(3)]) * (half[0] + offset)


def model_distance(shapes, X, margin: float | None = None) -> np.ndarray:
    """(n,) the models' signed distance from points X (n, 3) (the nearest of ``shapes``: the
    solids of one body or link), each rounded by its margin (or ``margin`` for all)."""
    X = np.asarray(X, dtype=float)
    out = np.full(len(X), np.inf)
    for m in shapes:
        S = solids(m.kind, np.broadcast_to(m.pos, (len(X), 3)), m.R, m.half, m.margin if margin is None else margin)
        out = np.minimum(out, signed_distance(S.core(), X) - S.margin)
    return out


class Prober:
    """A probe sphere on a PyBullet client (a context manager: it is removed on exit)."""

    def __init__(self, client: int):
        self.client = client
        self.probe = -1

    def __enter__(self) -> "Prober":
        c = self.client
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=PROBE_RADIUS, physicsClientId=c)
        self.probe = pb.createMultiBody(0.0, shape, -1, [0.0, 0.0, 10.0], physicsClientId=c)
        return self

    def __exit__(self, *exc) -> None:
        pb.removeBody(self.probe, physicsClientId=self.client)

    def pybullet(self, X, body: int, link: int) -> np.ndarray:
        """(n,) PyBullet's distance from the probe at each point X (n, 3) to ``body`` (its link
        ``link``; -1: the base), the probe's radius added back."""
        c, out = self.client, []
        for x in np.asarray(X, dtype=float).tolist():
            pb.resetBasePositionAndOrientation(self.probe, x, (0, 0, 0, 1), physicsClientId=c)
            pts = pb.getClosestPoints(self.probe, body, 1.0, -1, link, physicsClientId=c)
            out.append(min((pt[8] for pt in pts), default=1.0) + PROBE_RADIUS)
        return np.array(out)

    def compare(self, shapes, m: Solid, body: int, link: int, margin: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(PyBullet's, the models') distances at the probes around solid ``m`` of ``shapes``
        (each rounded by its margin, or ``margin`` for all)."""
        X = m.pos + probe_points(m.kind, m.half) @ m.R.T
        return self.pybullet(X, body, link), model_distance(shapes, X, margin)

    def fit(self, shapes: list, body: int, link: int, where: str, rounds: int = 4) -> list:
        """The solids of one body or link (``shapes``, modified in place and returned), each model
        confirmed at the probes around it: a model whose distance PyBullet's undercuts by more
        than :data:`PROBE_BELOW` is grown until it bounds them (then it is not exact); an exact
        model that PyBullet's distances exceed by more than :data:`PROBE_ABOVE` is a lower bound
        only. Spheres are PyBullet's own."""
        for m in shapes:
            if m.kind == "sphere":
                continue
            got, want = self.compare(shapes, m, body, link)
            grown = 0
            while (low := float(np.max(want - got))) > PROBE_BELOW:
                if grown == rounds:
                    raise ArmtwinError(f"{where}: PyBullet's distances to its {m.kind} stay {low:.6f} m below every "
                                       "solid the table builder tried to bound them with; please report this robot")
                m.half = m.half + 2.0 * low + 1e-4            # a shape we do not know: a solid that contains it
                m.exact = False
                grown += 1
                got, want = self.compare(shapes, m, body, link)
            if m.exact and float(np.max(got - want)) > PROBE_ABOVE:
                m.exact = False
        return shapes
