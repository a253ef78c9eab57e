"""Checking a TCP target up front: within reach, clear of the obstacles, and reachable by a
collision-free joint state — before any table is filled or any arm moves.

:func:`check_target` raises one :class:`~armtwin.errors.ArmtwinError` naming the target and,
when one is to blame, the obstacle (:func:`target_reach` returns the verdict instead, for a
caller that treats a twin's "out of reach" as provisional); :func:`ik_solutions` is the multi-start inverse kinematics
on the parameter set's symbolic model it uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec, vec3

#: m: a target closer than this to an obstacle's surface counts as on it
ON_SURFACE_M = 0.002
#: m: an IK solution closer than this to the target reaches it
REACH_TOL_M = 1e-4


def ik_solutions(ps, target, n_starts: int = 32, seed: int = 0, iterations: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Joint states within the limits whose model TCP is nearest ``target``, from ``n_starts``
    seeded starts (the home pose first), all at once: Levenberg-Marquardt on the symbolic model,
    each step clipped into the joint limits and kept only when it brings the TCP closer.
    Returns ``(q (K, 3), error (K,) m)``, nearest first."""
    target = vec3(target, "target")
    lo, hi = ps.lower, ps.upper
    rng = np.random.default_rng(seed)
    q = np.vstack([np.clip(ps.home, lo, hi), rng.uniform(lo, hi, size=(n_starts - 1, 3))])
    p, fk = ps.p, ps.family.fk
    h = 1e-7 * np.maximum(hi - lo, 1.0)
    eye = np.eye(3)
    f = fk(q, p) - target
    err = np.linalg.norm(f, axis=1)
    lam = np.full(len(q), 1e-3)
    for _ in range(iterations):
        probe = q[:, None, :] + h[None, :, None] * eye[None]                                   # (N, 3, 3)
        J = np.transpose((fk(probe, p) - (f + target)[:, None, :]) / h[None, :, None], (0, 2, 1))  # (N, xyz, q)
        JtJ = np.einsum("nij,nik->njk", J, J)
        damp = lam[:, None, None] * (np.einsum("nii->ni", JtJ)[:, :, None] * eye + 1e-12 * eye)
        dq = -np.linalg.solve(JtJ + damp, np.einsum("nij,ni->nj", J, f)[..., None])[..., 0]
        q_new = np.clip(q + dq, lo, hi)
        f_new = fk(q_new, p) - target
        err_new = np.linalg.norm(f_new, axis=1)
        better = err_new < err
        q[better], f[better], err[better] = q_new[better], f_new[better], err_new[better]
        lam = np.where(better, np.maximum(lam * 0.3, 1e-9), np.minimum(lam * 10.0, 1e6))
    order = np.argsort(err)
    return q[order], err[order]


def check_task_points(twin, pick, place, held_radius: float) -> None:
    """:func:`check_target` for a pick-and-place task: the pick point with the gripper empty, the
    place point carrying the sphere of ``held_radius`` (m)."""
    check_target(twin, pick, "pick point")
    twin.set_held(held_radius)
    try:
        check_target(twin, place, "place point")
    finally:
        twin.set_held(None)


@dataclass(frozen=True)
class TargetReach:
    """What :func:`target_reach` found: ``q``, a collision-free joint state that puts the TCP on
    the target (None when there is none); ``problem``: None, ``"obstacle"`` (the target lies
    inside or on an obstacle: the scene's verdict, whatever the arm), ``"reach"`` (out of the
    arm's reach) or ``"collision"`` (reachable only in collision) — the last two are verdicts on
    this parameter set, provisional while its lengths are in doubt; ``message``: the error."""

    q: np.ndarray | None
    problem: str | None
    message: str = ""


def check_target(twin, target, what: str = "target") -> np.ndarray:
    """A joint state of ``twin``'s arm that puts the TCP on ``target`` without a collision.

    Raises ArmtwinError when the target lies inside or on an obstacle (within
    :data:`ON_SURFACE_M`), is out of the arm's reach, or every joint state that reaches it
    collides; the message names ``what`` and the obstacle."""
    found = target_reach(twin, target, what)
    if found.q is None:
        raise ArmtwinError(found.message)
    return found.q


def target_reach(twin, target, what: str = "target") -> TargetReach:
    """:func:`check_target`'s verdict without raising (see :class:`TargetReach`)."""
    from armtwin.twin.probe import point_distances

    target = vec3(target, what)
    ps = twin.params
    where = f"{what} {fmt_vec(target)} m"
    dist = point_distances(twin, target)
    near = sorted((d, name) for name, d in dist.items() if d < ON_SURFACE_M)
    if near:
        d, name = near[0]
        how = (f"inside obstacle {name!r} ({-1000 * d:.1f} mm deep)" if d < -5e-5 else
               f"on obstacle {name!r}" + (f" ({1000 * d:.1f} mm from its surface)" if d >= 5e-5 else " (on its surface)"))
        return TargetReach(None, "obstacle", f"{where} lies {how}; expected a point at least "
                                             f"{1000 * ON_SURFACE_M:.0f} mm clear of the scene's obstacles")
    q, err = ik_solutions(ps, target)
    if err[0] > REACH_TOL_M:
        return TargetReach(None, "reach", f"{where} is out of reach of {ps.name}: the nearest point the arm reaches "
                                          f"within its joint limits is {1000 * err[0]:.1f} mm away "
                                          f"({fmt_vec(ps.family.fk(q[0], ps.p))} m); expected a point inside the workspace")
    reach = q[err <= REACH_TOL_M]
    hits: dict[str, int] = {}
    saved = twin.q
    try:
        for qi in reach:
            pairs = twin.contacts(qi)
            if not pairs:
                return TargetReach(qi, None)
            for a, b in pairs:
                for name in (a, b):
                    if name in dist or name == "held":
                        hits[name] = hits.get(name, 0) + 1
    finally:
        if np.all(np.isfinite(saved)):
            twin.set_q(saved)
    blame = max(hits, key=lambda k: hits[k]) if hits else "the arm itself"
    blamed = f"obstacle {blame!r}" if blame in dist else ("the held object" if blame == "held" else blame)
    return TargetReach(None, "collision", f"{where} is reachable only in collision: every joint state of {ps.name} "
                                          f"that puts the TCP there collides (with {blamed}); expected a target the "
                                          "arm can reach freely")
