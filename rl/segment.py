"""A straight joint-space segment proven free by clearance (arrays and callables only).

Along ``q(t) = q_a + t (q_b - q_a)``, ``t`` in [0, 1], no point of the arm moves faster than
``sum_j |q_b[j] - q_a[j]| rates[j]``: ``rates[j]`` bounds how far any arm point moves per unit
of joint ``j`` (a revolute joint: the farthest arm point's distance from its axis; a prismatic
joint: 1, the travel itself). The same bound holds for one link relative to another (only the
joints between them move it), so it covers self-collision as well as the obstacles. With ``D``
that sum, two samples ``t_a < t_b`` with clearances ``c_a, c_b > 0`` and ``c_a + c_b > D (t_b -
t_a)`` prove that nothing is touched between them: a point would have to cover ``c_a`` from one
side and ``c_b`` from the other. The proof starts from uniform samples at most
:data:`~armtwin.rl.motion.MOTION_RESOLUTION` of motion apart, and bisects every gap that fails
the test until it passes (free), a sample touches (blocked there), or the gap shrinks below
:data:`MIN_GAP_M` of motion (the arm would pass within a hair of something: blocked) — the
scheme :func:`armtwin.rl.fill_generic.prove_moves` uses for the grid's moves.

:func:`motion_rates` derives the rates from an arm model's arrays (the screw axes and the balls
covering the links, as :class:`armtwin.twin.geometry.ArmModel` holds them) by a bound along the
kinematic chain that holds in every joint state, not only in the states sampled;
:func:`prove_segment` runs the proof with a ``clearance_at(Q, dmax)`` callable;
:class:`SegmentChecker` is the ``segment_collides(q_a, q_b)`` callable the planners take
(``True``: not proven free), and says what blocks a segment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .motion import MOTION_RESOLUTION

#: m: a gap is refined until the arm moves less than this across it; a gap that still fails the
#: clearance test is blocked (the arm would pass within this of an obstacle or itself)
MIN_GAP_M = 1e-4
#: m: added to every covering ball (PyBullet's collision margin: its shapes never reach farther)
BALL_SLACK_M = 1e-3
#: clearances are read up to a hair above what a uniform gap needs (the gap test is strict)
_CAP = 1.0 + 1e-6
#: ties within this fraction of the motion count against the proof (floating point)
_TIE = 1e-9

ClearanceFn = Callable[[np.ndarray, float], np.ndarray]


def motion_rates(model, lower, upper) -> np.ndarray:
    """(n,) per joint: a bound (m per rad, or m per m) on how fast any arm point moves with that
    joint, in every joint state within ``lower``/``upper``.

    ``model`` has an arm model's arrays (:class:`armtwin.twin.geometry.ArmModel`): ``ref`` (n,)
    the reference joint state; ``omega``, ``point`` (n, 3) each joint's axis and a point on it
    there (for a prismatic joint: its child frame's origin); ``revolute`` (n,); ``ball_pos``
    (B, 3), ``ball_radii`` (B,), ``ball_joint`` (B,) the balls covering every moving solid at
    ``ref`` and the last joint that moves each (-1: fixed).

    A revolute joint ``j`` moves a point at ``dist(point, axis j) <= |point - p_j|`` per radian
    (``p_j`` on the axis). Along the chain, ``|c - p_j| <= sum_{k=j+1..m} |p_k - p_{k-1}| + |c - p_m|``
    for a ball centre ``c`` on the link after joint ``m``: ``|c - p_m|`` is fixed (both on that
    link), and so is ``|p_k - p_{k-1}|`` for a revolute joint ``k`` (``p_k`` on its axis, fixed
    to the link before it); a prismatic joint ``k`` adds at most its travel from ``ref``.
    """
    ref = np.asarray(model.ref, dtype=float)
    n = len(ref)
    point = np.asarray(model.point, dtype=float)
    revolute = [bool(r) for r in model.revolute]
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    travel = np.maximum(np.abs(upper - ref), np.abs(lower - ref))
    link = np.zeros(n)                 # bound of |p_k - p_{k-1}| in every state (k >= 1)
    for k in range(1, n):
        link[k] = float(np.linalg.norm(point[k] - point[k - 1])) + (0.0 if revolute[k] else float(travel[k]))
    centres = np.asarray(model.ball_pos, dtype=float).reshape(-1, 3)
    radii = np.asarray(model.ball_radii, dtype=float) + BALL_SLACK_M
    joint = np.asarray(model.ball_joint, dtype=int)
    rates = np.zeros(n)
    for j in range(n):
        moved = joint >= j
        if not moved.any():
            continue
        if not revolute[j]:
            rates[j] = 1.0
            continue
        m = joint[moved]
        own = np.linalg.norm(centres[moved] - point[m], axis=1)
        chain = np.array([link[j + 1:mi + 1].sum() for mi in m])
        rates[j] = float(np.max(own + chain + radii[moved]))
    return rates


@dataclass(frozen=True)
class SegmentProof:
    """The outcome of :func:`prove_segment`: ``free`` (proven), and when not, ``t`` (the motion
    fraction where it failed), ``q`` (the joint state there), ``clearance`` (m, <= 0 where a
    sample touches; a hair above 0 where the arm passes too close to prove) and ``queries``
    (clearance queries asked)."""

    free: bool
    t: float | None
    q: np.ndarray | None
    clearance: float | None
    queries: int


def prove_segment(clearance_at: ClearanceFn, rates, q_a, q_b, *, resolution: float = MOTION_RESOLUTION,
                  min_gap: float = MIN_GAP_M) -> SegmentProof:
    """Prove the straight segment ``q_a -> q_b`` free (module docstring): ``clearance_at(Q, dmax)``
    gives the clearance (m) at joint states Q (N, n), read as ``dmax`` at or above it; ``rates``
    (n,) from :func:`motion_rates`; ``resolution`` (m): the most any point moves between the
    first samples; ``min_gap`` (m): the smallest gap refined."""
    q_a, q_b = np.asarray(q_a, dtype=float).ravel(), np.asarray(q_b, dtype=float).ravel()
    dq = q_b - q_a
    D = float(np.abs(dq) @ np.asarray(rates, dtype=float))
    n = max(0, int(np.ceil(D / resolution)) - 1)
    need = D / (2 * (n + 1))
    # a segment that does not move (D = 0) is free when its state is: any positive cap tells
    cap = need * _CAP if D > 0 else resolution
    t = np.linspace(0.0, 1.0, n + 2)

    def at(ts):
        return q_a + np.asarray(ts)[:, None] * dq

    c = np.asarray(clearance_at(at(t), cap), dtype=float)
    queries = len(t)
    bad = np.flatnonzero(c <= 0)
    if len(bad):
        k = int(bad[0])
        return SegmentProof(False, float(t[k]), at(t[k : k + 1])[0], float(c[k]), queries)
    if D == 0:
        return SegmentProof(True, None, None, None, queries)
    ta, tb, ca, cb = t[:-1], t[1:], c[:-1], c[1:]
    while True:
        open_ = D * (tb - ta) + _TIE * D >= ca + cb
        ta, tb, ca, cb = ta[open_], tb[open_], ca[open_], cb[open_]
        if len(ta) == 0:
            return SegmentProof(True, None, None, None, queries)
        small = D * (tb - ta) < 2.0 * min_gap
        if small.any():
            k = int(np.flatnonzero(small)[0])
            tm = 0.5 * (ta[k] + tb[k])
            return SegmentProof(False, float(tm), at([tm])[0], float(min(ca[k], cb[k])), queries)
        tm = 0.5 * (ta + tb)
        cm = np.asarray(clearance_at(at(tm), cap), dtype=float)
        queries += len(tm)
        bad = np.flatnonzero(cm <= 0)
        if len(bad):
            k = int(bad[np.argmin(tm[bad])])
            return SegmentProof(False, float(tm[k]), at(tm[k : k + 1])[0], float(cm[k]), queries)
        ta, tb = np.concatenate([ta, tm]), np.concatenate([tm, tb])
        ca, cb = np.concatenate([ca, cm]), np.concatenate([cm, cb])


class SegmentChecker:
    """``segment_collides(q_a, q_b) -> bool`` for the planners: True unless the straight segment
    is proven free by :func:`prove_segment`. ``contacts(q)`` (optional) names the colliding pairs
    at a joint state, for :meth:`explain`. ``queries`` counts the clearance queries asked."""

    def __init__(self, clearance_at: ClearanceFn, rates, contacts: Callable[[np.ndarray], list] | None = None, *,
                 resolution: float = MOTION_RESOLUTION, min_gap: float = MIN_GAP_M):
        self.clearance_at = clearance_at
        self.rates = np.asarray(rates, dtype=float)
        self.contacts = contacts
        self.resolution, self.min_gap = float(resolution), float(min_gap)
        self.queries = 0

    def prove(self, q_a, q_b) -> SegmentProof:
        proof = prove_segment(self.clearance_at, self.rates, q_a, q_b, resolution=self.resolution,
                              min_gap=self.min_gap)
        self.queries += proof.queries
        return proof

    def __call__(self, q_a, q_b) -> bool:
        return not self.prove(q_a, q_b).free

    def blocking(self, q_a, q_b) -> tuple[str, np.ndarray] | None:
        """What blocks the segment and where: None when it is proven free, else ``(what, q)``
        with ``what`` the colliding pairs at ``q`` (``"link3-post"``), or a touch or a pass
        too close to prove when no pair is in contact there."""
        proof = self.prove(q_a, q_b)
        if proof.free or proof.q is None:
            return None
        pairs = self.contacts(proof.q) if self.contacts is not None else []
        if pairs:
            return ", ".join("-".join(p) for p in pairs), proof.q
        if proof.clearance is not None and proof.clearance <= 0:
            return "a touch of an obstacle or the arm", proof.q
        return f"a pass within {1000 * self.min_gap:.1f} mm of an obstacle or the arm", proof.q

    def explain(self, q_a, q_b) -> str:
        """``""`` when the segment is proven free, else what blocks it and where
        (``"link3-post at [0.1, 0.2, 0.3]"``)."""
        found = self.blocking(q_a, q_b)
        return "" if found is None else f"{found[0]} at {np.round(found[1], 4).tolist()}"
