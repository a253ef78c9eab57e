"""Inverse kinematics of any robot model (numpy only): every distinct solution of a TCP point,
and the solutions whose whole approach line the arm can follow.

The model is anything with :class:`armtwin.urdf.RobotModel`'s ``nq``, ``lower``, ``upper``,
``continuous``, ``joint_types``, ``tcp(Q)`` and ``jacobian(Q)`` (vectorised over ``Q (..., nq)``).

- :func:`solve_ik` runs damped least squares with Levenberg-Marquardt damping on many seeds at
  once: ``dq = J^T (J J^T + lambda I)^-1 e``, ``lambda`` lowered after a step that brings the TCP
  closer and raised (the step refused) otherwise; every step is clipped into the joint limits,
  with the joints pushed against a limit frozen for that step (an active set), and a continuous
  joint wrapped into [-pi, pi).
- :func:`ik_branches` seeds it with the home pose first, then seeded random states within the
  limits, and keeps the distinct solutions within the tolerance (default
  :data:`IK_TOLERANCE_M`, 0.5 mm): the *branches* (a 3-joint arm has a few, elbow up / down,
  shoulder front / back; a redundant arm as many as there are seeds). The caller picks among them,
  e.g. the one whose final straight segment the twin proves free.
- :func:`ik_from_seed`: the solution nearest a given joint state (the lattice's snap to a TCP
  goal, :class:`armtwin.rl.lattice.TcpGoal`).
- :func:`approach_lines`: for a TCP point and a straight approach line above it (pick-place's
  vertical approach), the branches that follow the whole line continuously — each as its joint
  states along the line, for the caller to test with the twin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtwin.errors import ArmtwinError

#: m: the largest TCP error of a solution (the exact final approach's guarantee)
IK_TOLERANCE_M = 5e-4
#: m: solving stops below this error
CONVERGED_M = 1e-9
#: rad: two solutions closer than this in every revolute joint are one branch (a prismatic
#: joint: a tenth of it, in m)
DISTINCT_RAD = 0.1
_MAX_STEP = 0.5          # rad (or m): the largest change of one joint per iteration
#: a seed whose damping has grown this large (its steps refused again and again) is stuck: done
_STUCK_DAMPING = 1e3


def _limits(model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cont = np.asarray(model.continuous, dtype=bool).reshape(model.nq)
    return np.asarray(model.lower, dtype=float), np.asarray(model.upper, dtype=float), cont


def _into_limits(Q: np.ndarray, lo: np.ndarray, hi: np.ndarray, cont: np.ndarray) -> np.ndarray:
    wrapped = np.mod(Q + np.pi, 2 * np.pi) - np.pi
    return np.where(cont, wrapped, np.clip(Q, lo, hi))


def _target(target, k: int | None = None) -> np.ndarray:
    t = np.asarray(target, dtype=float)
    if t.shape[-1:] != (3,) or not np.all(np.isfinite(t)):
        raise ArmtwinError(f"an IK target must be finite x, y, z (m); got {np.asarray(target).tolist()}")
    return t if k is None else np.broadcast_to(t, (k, 3)).copy()


def solve_ik(model, targets, seeds, *, iterations: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Damped least squares from every seed (S, nq) towards its target ((S, 3) or one (3,)):
    ``(q (S, nq), error (S,) m)``, each ``q`` within the limits (see the module docstring)."""
    Q = np.array(seeds, dtype=float, ndmin=2)
    S, n = Q.shape
    if n != model.nq:
        raise ArmtwinError(f"IK seeds must have {model.nq} joint values; got shape {Q.shape}")
    T = _target(targets, S)
    lo, hi, cont = _limits(model)
    Q = _into_limits(Q, lo, hi, cont)
    f = T - model.tcp(Q)
    err = np.linalg.norm(f, axis=1)
    lam = np.full(S, 1e-3)
    eye = np.eye(3)
    for _ in range(int(iterations)):
        act = (err > CONVERGED_M) & (lam < _STUCK_DAMPING)       # converged, or stuck (every step refused)
        if not act.any():
            break
        a = np.flatnonzero(act)
        J = model.jacobian(Q[a])                                         # (k, 3, n)
        dq = _dls(J, f[a], lam[a], eye)
        # an active set: joints at a limit that the step pushes further are frozen, the step redone
        blocked = ~cont & (((Q[a] <= lo + 1e-12) & (dq < 0)) | ((Q[a] >= hi - 1e-12) & (dq > 0)))
        if blocked.any():
            dq = _dls(J * ~blocked[:, None, :], f[a], lam[a], eye)
        big = np.abs(dq).max(axis=1, keepdims=True)
        dq = dq * np.minimum(1.0, _MAX_STEP / np.maximum(big, 1e-300))
        Qn = _into_limits(Q[a] + dq, lo, hi, cont)
        fn = T[a] - model.tcp(Qn)
        en = np.linalg.norm(fn, axis=1)
        better = en < err[a]
        take = a[better]
        Q[take], f[take], err[take] = Qn[better], fn[better], en[better]
        lam[a] = np.where(better, np.maximum(lam[a] / 3.0, 1e-12), np.minimum(lam[a] * 5.0, _STUCK_DAMPING))
    return Q, err


def _dls(J: np.ndarray, e: np.ndarray, lam: np.ndarray, eye: np.ndarray) -> np.ndarray:
    A = np.einsum("kin,kjn->kij", J, J) + lam[:, None, None] * eye
    y = np.linalg.solve(A, e[..., None])[..., 0]
    return np.einsum("kin,ki->kn", J, y)


def seeds_for(model, n_seeds: int, seed: int = 0, home=None) -> np.ndarray:
    """(n_seeds, nq): ``home`` (default the zero state clipped into the limits) first, then
    uniform random states within the limits from ``numpy.random.default_rng(seed)``."""
    lo, hi, cont = _limits(model)
    first = np.clip(np.zeros(model.nq) if home is None else np.asarray(home, dtype=float).reshape(model.nq), lo, hi)
    rng = np.random.default_rng(seed)
    rest = rng.uniform(lo, hi, size=(max(0, int(n_seeds) - 1), model.nq))
    return np.vstack([first[None], rest])


def joint_gap(model, A, B) -> np.ndarray:
    """|A - B| per joint (..., nq), continuous joints the shorter way round."""
    d = np.abs(np.asarray(A, dtype=float) - np.asarray(B, dtype=float))
    cont = np.asarray(model.continuous, dtype=bool)
    return np.where(cont, np.minimum(d, 2 * np.pi - np.mod(d, 2 * np.pi)), d)


def _distinct_scale(model) -> np.ndarray:
    return np.where(np.array([t == "prismatic" for t in model.joint_types]), 0.1, 1.0)


@dataclass(frozen=True)
class IKBranches:
    """The distinct IK solutions of one TCP ``target``: ``q (K, nq)`` (nearest ``prefer`` first),
    ``error (K,)`` m, all within ``tolerance``; ``nearest_q``/``nearest_error``: the best attempt
    even when ``K == 0`` (what a message says about a point out of reach)."""

    target: np.ndarray
    q: np.ndarray
    error: np.ndarray
    nearest_q: np.ndarray
    nearest_error: float
    tolerance: float

    def __len__(self) -> int:
        return len(self.q)


def distinct_solutions(model, Q, err, *, distinct: float = DISTINCT_RAD) -> np.ndarray:
    """Indices of the rows of ``Q`` that are distinct branches, the smallest error first (ties: row
    order): a row is kept when it differs from every kept row by more than ``distinct`` rad (a
    prismatic joint: a tenth, m) in some joint."""
    scale = _distinct_scale(model) * float(distinct)
    kept: list[int] = []
    for i in np.argsort(np.asarray(err), kind="stable").tolist():
        if all(np.any(joint_gap(model, Q[i], Q[j]) > scale) for j in kept):
            kept.append(i)
    return np.array(kept, dtype=np.int64)


def ik_branches(model, target, *, home=None, n_seeds: int = 32, seed: int = 0, iterations: int = 100,
                tolerance: float = IK_TOLERANCE_M, distinct: float = DISTINCT_RAD, prefer=None) -> IKBranches:
    """Every distinct IK solution of ``target`` (3,) found from ``n_seeds`` seeds (:func:`seeds_for`),
    nearest ``prefer`` (default the first seed, home) first in the joint metric (ties: seed order)."""
    t = _target(target).reshape(3)
    if int(n_seeds) < 1:
        raise ArmtwinError(f"n_seeds must be >= 1; got {n_seeds}")
    seeds = seeds_for(model, n_seeds, seed, home)
    Q, err = solve_ik(model, t, seeds, iterations=iterations)
    best = int(np.argmin(err))
    ok = np.flatnonzero(err <= float(tolerance))
    keep = ok[distinct_solutions(model, Q[ok], err[ok], distinct=distinct)]
    ref = seeds[0] if prefer is None else np.asarray(prefer, dtype=float).reshape(model.nq)
    order = np.argsort(joint_gap(model, Q[keep], ref).sum(axis=1), kind="stable")
    keep = keep[order]
    return IKBranches(target=t, q=Q[keep].copy(), error=err[keep].copy(), nearest_q=Q[best].copy(),
                      nearest_error=float(err[best]), tolerance=float(tolerance))


def ik_from_seed(model, target, q_seed, *, iterations: int = 100, tolerance: float = IK_TOLERANCE_M):
    """The solution of ``target`` reached from ``q_seed`` (nq,) by :func:`solve_ik`, or None when
    its error stays above ``tolerance``."""
    Q, err = solve_ik(model, target, np.asarray(q_seed, dtype=float)[None], iterations=iterations)
    return Q[0] if err[0] <= tolerance else None


# ------------------------------------------------------------------------------ approach lines
@dataclass(frozen=True)
class ApproachLine:
    """One branch along an approach line: ``q (M, nq)`` from the top of the line down to the
    point, at ``points (M, 3)``, with the TCP ``error (M,)`` m of each."""

    q: np.ndarray
    points: np.ndarray
    error: np.ndarray


def line_points(point, height: float, direction=(0.0, 0.0, 1.0), spacing: float = 0.005) -> np.ndarray:
    """(M, 3): ``point + s * direction`` for ``s`` from ``height`` down to 0, at most ``spacing``
    apart (``direction`` normalised)."""
    p = _target(point).reshape(3)
    d = np.asarray(direction, dtype=float).reshape(3)
    if not (np.all(np.isfinite(d)) and np.linalg.norm(d) > 0):
        raise ArmtwinError(f"the approach direction must be a non-zero finite vector; got {d.tolist()}")
    if not (float(height) > 0 and np.isfinite(height)) or not float(spacing) > 0:
        raise ArmtwinError(f"the approach line needs a height > 0 m and a spacing > 0 m; got {height} and {spacing}")
    m = max(1, int(np.ceil(float(height) / float(spacing))))
    s = np.linspace(float(height), 0.0, m + 1)
    return p + s[:, None] * (d / np.linalg.norm(d))


def approach_lines(model, point, height: float, *, direction=(0.0, 0.0, 1.0), spacing: float = 0.005,
                   max_joint_step: float = 0.2, tolerance: float = IK_TOLERANCE_M, home=None, n_seeds: int = 32,
                   seed: int = 0, prefer=None) -> list[ApproachLine]:
    """The IK branches of ``point`` whose TCP can follow the whole straight line up to
    ``point + height * direction`` (default vertical): each branch at the point is tracked up the
    line (:func:`line_points`), every sample solved from the previous one; a branch is dropped
    when a sample misses ``tolerance`` or a joint jumps more than ``max_joint_step`` (rad; a
    prismatic joint a tenth, m) between samples (a branch switch, or a singularity). Returned in
    :func:`ik_branches`' order, each line from the top down to the point."""
    branches = ik_branches(model, point, home=home, n_seeds=n_seeds, seed=seed, tolerance=tolerance, prefer=prefer)
    pts = line_points(point, height, direction, spacing)[::-1]          # from the point up
    if len(branches) == 0:
        return []
    K, M = len(branches), len(pts)
    lines = np.empty((K, M, model.nq))
    errs = np.empty((K, M))
    lines[:, 0], errs[:, 0] = branches.q, branches.error
    alive = np.ones(K, dtype=bool)
    step = _distinct_scale(model) * float(max_joint_step)
    for m in range(1, M):
        a = np.flatnonzero(alive)
        if a.size == 0:
            break
        Q, e = solve_ik(model, pts[m], lines[a, m - 1], iterations=30)
        jump = np.any(joint_gap(model, Q, lines[a, m - 1]) > step, axis=1)
        alive[a[(e > tolerance) | jump]] = False
        lines[a, m], errs[a, m] = Q, e
    return [ApproachLine(q=lines[k, ::-1].copy(), points=pts[::-1].copy(), error=errs[k, ::-1].copy())
            for k in np.flatnonzero(alive)]
