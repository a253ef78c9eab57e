"""The reference table fill: any number of joints, any geometry (meshes too), PyBullet for every
state, and the motion proof by clearance along each move.

It is what :func:`armtwin.rl.build_table` uses where the fast bounds engines
(:mod:`armtwin.rl.fill_rotational`, :mod:`armtwin.rl.fill_generic`: three joints, primitive
shapes) cannot model the arm, and what those fast paths are tested against:

- **states**: ``twin.collides_unchecked`` at every grid state, so a verdict is the twin's (and
  equals a naive PyBullet loop over the same URDF and scene, state by state);
- **motions**: a move changes joint ``j`` by one grid step. No point of the arm travels more than
  ``D_j`` over it (:func:`displacement_bounds`: the step for a prismatic joint; for a revolute one
  the step times an upper bound of the distance from the joint's origin of every collision
  solid it moves, from the URDF's origins, limits and geometry by the triangle inequality, so the
  bound holds at every state). Between motion fractions ``t_a < t_b`` a point travels at most
  ``D_j (t_b - t_a)``, so clearances ``c_a + c_b > D_j (t_b - t_a)`` at the two samples prove
  the stretch free. The proof starts from the two end states and bisects a stretch that fails
  (far from everything, a move is proven with a few samples; near an obstacle the samples
  crowd where the clearance is small), until every stretch passes (free), a sample is in
  contact, or a stretch shrinks below :data:`MIN_GAP_M` of displacement (marked colliding: the
  arm would pass within a hair of something). Nothing thicker than zero is tunnelled.

Slow by design (a Python loop of PyBullet queries): fine for small grids and sub-chains; the fast
engines exist for the families' big tables.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

import math

import numpy as np
from numpy.typing import ArrayLike

from armtwin.urdf import load_mesh

from .derive import has_up, states_q

if TYPE_CHECKING:
    from .grid import Grid
    from armtwin.twin import Twin

__all__ = ["MIN_GAP_M", "displacement_bounds", "fill_reference", "geometry_radius", "prove_move"]

#: m: a stretch of a move is bisected until the arm moves less than this across it
MIN_GAP_M = 1e-4
#: m: added to every solid's radius (PyBullet's collision margins on convex shapes)
MARGIN_PAD_M = 0.005
#: ties within this fraction of D count against the proof (floating point)
_TIE = 1e-9


def geometry_radius(geometry: Any) -> float:
    """The largest distance (m) of a collision element's points from its link frame's origin."""
    off = math.sqrt(sum(float(v) ** 2 for v in geometry.xyz))
    if geometry.kind == "box":
        return off + 0.5 * math.sqrt(sum(float(d) ** 2 for d in geometry.dims))
    if geometry.kind == "cylinder":
        r, length = (float(v) for v in geometry.dims[:2])
        return off + math.hypot(r, 0.5 * length)
    if geometry.kind == "sphere":
        return off + float(geometry.dims[0])
    vertices = np.asarray(load_mesh(geometry).vertices, dtype=float)
    return off + (float(np.linalg.norm(vertices, axis=1).max()) if len(vertices) else 0.0)


def displacement_bounds(model: Any, step: np.ndarray, held_radius: float | None = None) -> np.ndarray:
    """(nq,) per joint: an upper bound (m) of how far any point of the arm's collision solids
    (and of a held sphere at the tip) travels when that joint moves by ``step[j]``, at any
    state of the other joints."""
    children: dict[str, list] = {}
    for jt in model.all_joints:
        children.setdefault(jt.parent, []).append(jt)
    radius = {lk.name: max([geometry_radius(g) + MARGIN_PAD_M for g in lk.collisions], default=0.0)
              for lk in model.all_links}

    def reach(link: str) -> float:
        """Upper bound of the distance of every solid at or below ``link`` from ``link``'s origin."""
        best = radius.get(link, 0.0)
        if held_radius is not None and link == model.tip:
            best = max(best, float(held_radius) + MARGIN_PAD_M)
        for jt in children.get(link, []):
            travel = max(abs(jt.lower), abs(jt.upper)) if jt.type == "prismatic" else 0.0
            best = max(best, float(np.linalg.norm(jt.origin[:3, 3])) + travel + reach(jt.child))
        return best

    out = np.zeros(model.nq)
    for j, jt in enumerate(model.joints):
        s = abs(float(step[j]))
        out[j] = s if jt.type == "prismatic" else s * reach(jt.child)
    return out


def prove_move(clearance_at: Callable[..., Any], q0: ArrayLike, j: int, step: float, upper: float, D: float, n: int,
               c0: float, c1: float) -> tuple[bool, int, bool]:
    """Whether the move ``q0 -> q0 + step e_j`` (joint j clipped at ``upper``) is proven free
    (see the module docstring), and how many clearances it asked. ``clearance_at(q)``: the
    twin's clearance at one state; ``c0``/``c1``: the end states'; ``n``: interior samples to
    start from. The third value: whether a refusal came from a sample that touched (clearance
    <= 0), not from a gap left unproven."""
    if D <= 0:
        return c0 > 0 and c1 > 0, 0, not (c0 > 0 and c1 > 0)

    def at(t: float) -> float:
        q = np.array(q0, dtype=float)
        q[j] = min(q[j] + t * step, upper)
        return float(clearance_at(q))

    ts = [k / (n + 1) for k in range(n + 2)]
    cs = [c0] + [at(t) for t in ts[1:-1]] + [c1]
    asked = n
    if min(cs) <= 0:
        return False, asked, True
    stack = list(zip(ts[:-1], ts[1:], cs[:-1], cs[1:]))
    while stack:
        ta, tb, ca, cb = stack.pop()
        if ca + cb > D * (tb - ta) + _TIE * D:
            continue
        if D * (tb - ta) < 2.0 * MIN_GAP_M:
            return False, asked, False
        tm = 0.5 * (ta + tb)
        cm = at(tm)
        asked += 1
        if cm <= 0:
            return False, asked, True
        stack += [(ta, tm, ca, cm), (tm, tb, cm, cb)]
    return True, asked, False


def fill_reference(twin: "Twin", grid: Grid, Q: np.ndarray | None, motions: bool, motion_resolution: float,
                   workers: int, bar: Any) -> tuple[np.ndarray, np.ndarray, int, list[int], list[float], np.ndarray]:
    """(collides (S,), motion_up (S, n), PyBullet queries, interior samples per joint, the
    clearance (m) uniform samples would need per joint, touch (S, n): refused moves where a
    sample touched) of ``grid`` for ``twin``, in this process (``workers`` unused). ``Q``: the
    grid's states (None: computed)."""
    model = twin.model
    S, n_j = grid.n_states, grid.n_joints
    Q = states_q(grid) if Q is None else np.asarray(Q, dtype=float)
    collides = np.zeros(S, dtype=bool)
    chunk = 4096
    for a in range(0, S, chunk):
        collides[a:a + chunk] = twin.collides_unchecked(Q[a:a + chunk])
        if bar is not None:
            bar.update(min(chunk, S - a))
    checks = S
    motion_up = np.zeros((S, n_j), dtype=bool)
    D = displacement_bounds(model, grid.step_size, twin.held_radius)
    # what uniform samples motion_resolution apart would take (the bisection usually needs fewer)
    samples = [max(0, int(math.ceil(float(d) / motion_resolution)) - 1) for d in D]
    need = [float(d) / (2 * (k + 1)) for d, k in zip(D, samples)]
    touch = np.zeros((S, n_j), dtype=bool)
    if not motions:
        return collides, motion_up, checks, samples, need, touch
    cap = float(max(D.max(), motion_resolution))     # clearances read up to this: more proves nothing more
    clear = np.full(S, -np.inf)
    free = np.flatnonzero(~collides)
    if len(free):
        clear[free] = twin.clearance_batch(Q[free], cap)
        checks += len(free)
    strides = grid.strides()
    upper = twin.params.upper

    def at(q):
        return twin.clearance_batch(q[None, :], cap)[0]

    for j in range(n_j):
        s_all = np.flatnonzero(has_up(grid, j))
        s_all = s_all[~collides[s_all] & ~collides[s_all + strides[j]]]
        for s in s_all.tolist():
            ok, asked, touched = prove_move(at, Q[s], j, float(grid.step_size[j]), float(upper[j]), float(D[j]),
                                            0, float(clear[s]), float(clear[s + strides[j]]))
            checks += asked
            motion_up[s, j] = not ok
            touch[s, j] = touched
        if bar is not None:
            bar.update(len(s_all))
    return collides, motion_up, checks, samples, need, touch
