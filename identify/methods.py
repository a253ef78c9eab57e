"""Identification methods: ``per-point`` (the paper's), ``lstsq`` (default) and ``nonlinear``.

All work on the affine model ``base2tcp = Y(q) @ p + c(q)`` (``regressor.py``) plus, when
given, the all-zero-pose measurement ``TCP_x(0, 0, 0) = zero_x`` as one extra row.

Before any numbers are reported the data's identifiability is checked (rank of the stacked
regressor and its condition number); undetermined parameters raise one ArmtwinError line
naming them and how many more distinct poses are needed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from typing import TYPE_CHECKING, Any, Callable, Sequence, cast

import numpy as np
from numpy.typing import ArrayLike

import scipy.linalg
import scipy.optimize

from armtwin.errors import ArmtwinError

from .regressor import regressor_for

if TYPE_CHECKING:
    from armtwin.urdf import Family

__all__ = ["Identification", "identify", "METHODS", "CONDITION_LIMIT", "check_identifiable",
           "stack_rows", "free_offsets"]

METHODS = ("per-point", "lstsq", "nonlinear")
# A stacked (weighted) regressor with a larger condition number is "poses too alike".
CONDITION_LIMIT = 1e4
_RANK_RTOL = 1e-9
# Distinct poses: joint values that differ by more than this (rad or m).
_DISTINCT_TOL = 1e-6
#: poses per chunk of the nonlinear fit's passes (its memory: about 1 kB per pose of a chunk)
NONLINEAR_CHUNK = 20_000


@dataclass
class Identification:
    """Result of :func:`identify`.

    ``parameters``/``std`` map length names to metres (``covariance``: the lengths' covariance,
    m^2, whose diagonal ``std`` is, for a parameter set's ``[uncertainty]``); for ``nonlinear`` the estimated joint
    zero offsets are in ``offsets`` / ``offsets_std`` (rad, m for a prismatic joint; the true
    joint value is the measured one plus the offset). ``per_point`` holds one dict per pose
    (per-point only). ``residuals`` (N, 3) are measured minus fitted TCP (m).
    """

    method: str
    n_points: int
    parameters: dict[str, float]
    std: dict[str, float]
    per_point: list[dict[str, float]]
    residual_rms_m: float
    condition_number: float
    family: str = ""
    robot: str | None = None
    nominal: dict[str, float] | None = None
    offsets: dict[str, float] = field(default_factory=dict)
    offsets_std: dict[str, float] = field(default_factory=dict)
    residuals: np.ndarray | None = None
    #: the lengths' covariance (m^2) in the family's parameter order (None: no standard errors)
    covariance: np.ndarray | None = None
    #: what the user should know about the result (why there are no standard errors)
    warnings: list[str] = field(default_factory=list)

    @property
    def p(self) -> np.ndarray:
        """The lengths as an array in the family's parameter order."""
        return np.array(list(self.parameters.values()), dtype=float)

    def to_json(self) -> dict:
        """The JSON object of ``armtwin identify --json`` (keys robot, method, n_points, parameters, std, per_point,
        residual_rms_m, condition_number). Nonlinear offsets appear in ``parameters``/``std``
        as ``q1_offset`` ... ``q3_offset``."""
        params = dict(self.parameters)
        std = dict(self.std)
        params.update({f"{k}_offset": v for k, v in self.offsets.items()})
        std.update({f"{k}_offset": v for k, v in self.offsets_std.items()})
        return {
            "robot": self.robot if self.robot is not None else self.family,
            "method": self.method,
            "n_points": int(self.n_points),
            "parameters": {k: float(v) for k, v in params.items()},
            "std": {k: float(v) for k, v in std.items()},
            "per_point": [{k: float(v) for k, v in d.items()} for d in self.per_point],
            "residual_rms_m": float(self.residual_rms_m),
            "condition_number": float(self.condition_number),
        }


#: m: the standard deviations a fit takes (below a nanometre the weights overflow the fit; a
#: metre is no measurement) and the largest TCP coordinate (armtwin.values.MAX_DISTANCE_M)
SIGMA_RANGE_M = (1e-9, 1.0)
#: a residual RMS this small (m) is rounding, not measurement noise: it gives no standard errors
EXACT_FIT_M = 1e-12


def _as_inputs(q, tcp, sigma):
    from armtwin.values import MAX_DISTANCE_M

    q = np.atleast_2d(np.asarray(q, dtype=float))
    tcp = np.atleast_2d(np.asarray(tcp, dtype=float))
    if q.ndim != 2 or q.shape[1] == 0 or tcp.shape != (len(q), 3):
        raise ArmtwinError(f"joint states and TCP positions must be (N, joints) and (N, 3) arrays; got "
                           f"{q.shape} and {tcp.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(tcp))):
        raise ArmtwinError("joint states and TCP positions must be finite numbers")
    if np.any(np.abs(tcp) > MAX_DISTANCE_M) or np.any(np.abs(q) > 1e3):
        raise ArmtwinError(f"TCP positions must lie within {MAX_DISTANCE_M:g} m of the base and joint values "
                           "within 1000 (rad or m); got implausible values")
    if sigma is not None:
        sigma = np.broadcast_to(np.asarray(sigma, dtype=float), tcp.shape).copy()
        lo, hi = SIGMA_RANGE_M
        if not np.all(np.isfinite(sigma)) or np.any(sigma < lo) or np.any(sigma > hi):
            raise ArmtwinError(f"standard deviations sigma must be finite and within {lo:g}..{hi:g} m; got "
                               f"{float(np.min(sigma)):g}..{float(np.max(sigma)):g}")
    return q, tcp, sigma


def _residual_scale(names, rows_distinct: int, cost: float, n_rows: int) -> tuple[float | None, list[str]]:
    """The variance of unit weight from the residual (``cost`` = sum of squares over ``n_rows``
    rows), or None with the reason: the distinct poses leave no redundancy (repeated poses only
    repeat their equations: their scatter says nothing about the lengths), or the fit is exact to
    rounding (a residual of 1e-17 m would claim lengths known to 1e-17 m)."""
    dof = rows_distinct - len(names)
    if dof <= 0:
        return None, [f"{rows_distinct} equations of distinct poses for {len(names)} unknowns: the fit is "
                      "determined exactly, its residual says nothing, so there are no standard errors (repeated "
                      "poses add no information); measure more distinct poses or give sx,sy,sz"]
    if n_rows == 0 or np.sqrt(cost / n_rows) < EXACT_FIT_M:
        return None, [f"the fit is exact to rounding (residual RMS {np.sqrt(cost / max(n_rows, 1)):.1e} m): the "
                      "data hold no measurement noise to estimate them from, so there are no standard errors; give "
                      "sx,sy,sz or measure on the arm"]
    return cost / dof, []


def stack_rows(family: "Family", q: ArrayLike, tcp: ArrayLike, zero_x: float | None = None,
               sigma: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked weighted linear system ``A p = b``: 3 rows per pose plus the zero-x row.

    Rows are divided by their sigma when given (the zero-x row by the mean x-sigma).
    Returns ``(A, b, w)`` with ``w`` the row weights (1/sigma, or ones).
    """
    reg = regressor_for(family)
    q, tcp = np.asarray(q, dtype=float), np.asarray(tcp, dtype=float)
    sigma = None if sigma is None else np.asarray(sigma, dtype=float)
    n = q.shape[0]
    A = reg.Y(q).reshape(3 * n, -1)
    b = (tcp - reg.c(q)).reshape(3 * n)
    w = np.ones(3 * n) if sigma is None else 1.0 / sigma.reshape(3 * n)
    if zero_x is not None:
        row, const = reg.zero_x_row()
        A = np.vstack([A, row])
        b = np.append(b, float(zero_x) - const)
        w = np.append(w, 1.0 if sigma is None else 1.0 / float(np.mean(sigma[:, 0])))
    return A * w[:, None], b * w, w


def _distinct_count(q) -> int:
    if len(q) == 0:
        return 0
    keys = np.round(np.asarray(q) / _DISTINCT_TOL).astype(np.int64)
    return int(len(np.unique(keys, axis=0)))


def _poses_needed(jac_of_q, A, n_cols, rng_limits, cond_limit) -> int:
    """How many more generic (random, seeded) poses make ``A`` full rank and well conditioned.

    New rows are scaled to the mean row norm of ``A`` so that weighting does not skew the count.
    """
    lower, upper = rng_limits
    rng = np.random.default_rng(0)
    cur = A
    norms = np.linalg.norm(A, axis=1) if A.shape[0] else np.ones(1)
    scale = float(np.mean(norms[norms > 0])) if np.any(norms > 0) else 1.0
    for extra in range(1, 16):
        qn = rng.uniform(lower, upper, size=(1, 3))
        rows = jac_of_q(qn).reshape(-1, n_cols)
        rn = float(np.mean(np.linalg.norm(rows, axis=1))) or 1.0
        cur = _r_factor(np.vstack([cur, rows * (scale / rn)]))
        s = np.linalg.svd(cur, compute_uv=False)
        if s[-1] > _RANK_RTOL * s[0] and s[0] / s[-1] < cond_limit:
            return extra
    return 16


def _r_factor(A: np.ndarray) -> np.ndarray:
    """The triangular factor R of ``A = Q R`` (at most n x n): the same singular values and right
    singular vectors as ``A``, in memory linear in the rows (an SVD of ``A`` with
    ``full_matrices=True`` builds a rows x rows matrix: 65 TiB for 10^6 poses)."""
    if A.shape[0] <= A.shape[1]:
        return A
    return cast(np.ndarray, np.linalg.qr(A, mode="r"))


def check_identifiable(names: Sequence[str], A: np.ndarray, *, n_poses: int, n_distinct: int,
                       jac_of_q: Callable[[np.ndarray], np.ndarray], limits: Any = None,
                       cond_limit: float = CONDITION_LIMIT, what: str = "the parameters") -> float:
    """Raise ArmtwinError unless ``A`` (stacked, weighted) determines every parameter.

    Returns the condition number. ``jac_of_q(q (1,3)) -> rows`` gives a new pose's rows, used
    to count how many more distinct poses are needed.
    """
    n = len(names)
    if A.shape[0] == 0:
        s = np.zeros(n)
        vt = np.eye(n)
    else:
        _, s, vt = np.linalg.svd(_r_factor(A), full_matrices=True)
        s = np.concatenate([s, np.zeros(max(0, n - len(s)))])[:n]
    smax = s[0] if s[0] > 0 else 1.0
    rank = int(np.sum(s > _RANK_RTOL * smax))
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    if rank == n and cond < cond_limit:
        return cond
    null = vt[rank:] if rank < n else vt[-1:]
    weight = np.sqrt(np.sum(null ** 2, axis=0))
    bad = [names[i] for i in range(n) if weight[i] > 1e-6] or list(names)
    lim = limits if limits is not None else (np.full(3, -1.0), np.ones(3))
    more = _poses_needed(jac_of_q, A if A.shape[0] else np.zeros((0, n)), n, lim, cond_limit)
    why = (f"rank {rank} of {n}" if rank < n
           else f"condition number {cond:.3g} > {cond_limit:g}, poses too alike")
    raise ArmtwinError(
        f"cannot identify {what}: {', '.join(bad)} not determined by {n_poses} pose(s) "
        f"({n_distinct} distinct; {why}); measure at least {more} more distinct pose(s)"
        f" (armtwin suggest-poses picks good ones)")


def free_offsets(family: "Family", p_nominal: ArrayLike | None = None) -> list[int]:
    """Joints whose zero offset is identifiable together with the lengths.

    An offset column that lies in the span of the length columns at generic poses (rrp: the
    linear axis' offset is the same as l4) is held at zero.
    """
    reg = regressor_for(family)
    p = np.ones(len(family.param_names)) * 0.1 if p_nominal is None else np.asarray(p_nominal)
    n_j = reg.n_joints
    qs = np.random.default_rng(1).uniform(-1.2, 1.2, size=(12, n_j))
    cols = reg.Y(qs).reshape(-1, len(p))
    jq = reg.jac_q(qs, p).reshape(-1, n_j)
    free = []
    base_rank = np.linalg.matrix_rank(cols)
    for j in range(n_j):
        trial = np.hstack([cols] + [jq[:, [k]] for k in free + [j]])
        if np.linalg.matrix_rank(trial) == base_rank + len(free) + 1:
            free.append(j)
    return free


def identify(family: "Family", q: ArrayLike, tcp: ArrayLike, *, zero_x: float | None = None,
             sigma: ArrayLike | None = None, method: str = "lstsq", nominal: Any = None, limits: Any = None,
             cond_limit: float = CONDITION_LIMIT) -> Identification:
    """Identify ``family``'s lengths from joint states ``q`` (N, 3) and TCP positions (N, 3).

    ``zero_x``: the measured TCP_x at the all-zero pose (m), used as one extra row.
    ``sigma``: per-axis standard deviations (N, 3) or a scalar (m); weights the fit and gives
    the standard errors (otherwise they come from the residuals). ``method``: ``per-point``,
    ``lstsq`` or ``nonlinear``. ``nominal``: a dict or array of lengths, reported beside the fit
    (and the nonlinear start if lstsq cannot give one). ``limits``: (lower, upper) joint
    limits used to draw generic poses when counting how many more are needed.
    Raises ArmtwinError for unidentifiable data.
    """
    if method not in METHODS:
        raise ArmtwinError(f"unknown identification method {method!r}; expected one of "
                           f"{', '.join(METHODS)}")
    q, tcp, sigma = _as_inputs(q, tcp, sigma)
    if zero_x is not None:
        from armtwin.values import MAX_DISTANCE_M, finite

        zero_x = finite(zero_x, "zero_x (the TCP's x at the all-zero pose, m)", limit=MAX_DISTANCE_M)
    names = tuple(family.param_names)
    nominal_d = None
    if nominal is not None:
        if hasattr(nominal, "items"):
            nominal_d = {k: float(nominal[k]) for k in names}
        else:
            nominal_d = dict(zip(names, map(float, np.asarray(nominal, dtype=float))))
    if method == "per-point":
        from .perpoint import per_point
        res = per_point(family, q, tcp, zero_x)
    elif method == "lstsq":
        res = _lstsq(family, q, tcp, zero_x, sigma, limits, cond_limit)
    else:
        res = _nonlinear(family, q, tcp, zero_x, sigma, limits, cond_limit, nominal_d)
    res.family = family.name
    res.nominal = nominal_d
    return res


def _lstsq(family, q, tcp, zero_x, sigma, limits, cond_limit) -> Identification:
    reg = regressor_for(family)
    names = tuple(family.param_names)
    A, b, w = stack_rows(family, q, tcp, zero_x, sigma)
    distinct = _distinct_count(q)
    cond = check_identifiable(names, A, n_poses=len(q), n_distinct=distinct,
                              jac_of_q=lambda qn: reg.Y(qn), limits=limits,
                              cond_limit=cond_limit)
    p = cast(Any, scipy.linalg.lstsq(A, b))[0]
    r = A @ p - b
    ata_inv = scipy.linalg.inv(A.T @ A)
    cov, warnings = None, []
    if sigma is not None:
        cov = ata_inv
    else:
        scale, warnings = _residual_scale(names, 3 * distinct + (zero_x is not None), float(r @ r), len(r))
        cov = None if scale is None else ata_inv * scale
    std = {} if cov is None else dict(zip(names, np.sqrt(np.diag(cov))))
    resid = tcp - reg.tcp(q, p)
    return Identification(
        method="lstsq", n_points=len(q), parameters=dict(zip(names, map(float, p))),
        std={k: float(v) for k, v in std.items()}, per_point=[],
        residual_rms_m=float(np.sqrt(np.mean(resid ** 2))), condition_number=cond,
        residuals=resid, covariance=_symmetric(cov), warnings=warnings)


def _nonlinear(family, q, tcp, zero_x, sigma, limits, cond_limit, nominal_d) -> Identification:
    """Lengths plus joint zero offsets by Levenberg-Marquardt from the lstsq fit, on chunks of
    poses (:mod:`.chunked_lm`: memory linear in a chunk, not in the poses)."""
    from .chunked_lm import linearise, solve

    reg = regressor_for(family)
    names = tuple(family.param_names)
    npar = len(names)
    try:
        p0 = _lstsq(family, q, tcp, zero_x, sigma, limits, cond_limit).p
    except ArmtwinError:
        if nominal_d is None:
            raise
        p0 = np.array([nominal_d[k] for k in names])
    free = free_offsets(family, p0)
    n = len(q)
    wz = 1.0 if sigma is None else 1.0 / float(np.mean(sigma[:, 0]))

    def unpack(x):
        dq = np.zeros(reg.n_joints)
        dq[free] = x[npar:]
        return x[:npar], dq

    def rows(qq, p):
        return np.concatenate([reg.Y(qq), reg.jac_q(qq, p)[:, :, free]], axis=2)

    def chunks(x):
        p, dq = unpack(x)
        for i in range(0, n, NONLINEAR_CHUNK):
            part = slice(i, i + NONLINEAR_CHUNK)
            qq = q[part] + dq
            w = np.ones((len(qq), 3)) if sigma is None else 1.0 / sigma[part]       # per coordinate
            yield ((reg.tcp(qq, p) - tcp[part]) * w).ravel(), (rows(qq, p) * w[:, :, None]).reshape(-1, len(x))
        if zero_x is not None:
            yield (np.array([(reg.tcp(dq, p)[0] - zero_x) * wz]),
                   (np.concatenate([reg.Y(dq)[0], reg.jac_q(dq, p)[0, free]]) * wz)[None])

    labels = names + tuple(f"q{j + 1}" for j in free)
    x0 = np.concatenate([p0, np.zeros(len(free))])
    # Identifiability of the joint problem at the start, then at the answer (R has J's singular values).
    start, distinct = linearise(chunks, x0), _distinct_count(q)
    check_identifiable(labels, start.R, n_poses=n, n_distinct=distinct,
                       jac_of_q=lambda qn: rows(qn, p0), limits=limits, cond_limit=cond_limit,
                       what="lengths and joint offsets")
    sol = solve(chunks, x0)
    cond = check_identifiable(labels, sol.R, n_poses=n, n_distinct=distinct,
                              jac_of_q=lambda qn: rows(qn, sol.x[:npar]), limits=limits, cond_limit=cond_limit,
                              what="lengths and joint offsets")
    r_inv = scipy.linalg.solve_triangular(sol.R, np.eye(len(sol.x)))
    cov = r_inv @ r_inv.T                                     # inv(J^T J) = inv(R) inv(R)^T
    warnings: list[str] = []
    if sigma is None:
        scale, warnings = _residual_scale(labels, 3 * distinct + (zero_x is not None), float(sol.cost), sol.rows)
        cov = None if scale is None else cov * scale
    sd = np.sqrt(np.diag(cov)) if cov is not None else None
    p, dq = unpack(sol.x)
    resid = tcp - reg.tcp(q + dq, p)
    std = {} if sd is None else dict(zip(names, map(float, sd[:npar])))
    off_std = {} if sd is None else {f"q{j + 1}": float(s) for j, s in zip(free, sd[npar:])}
    return Identification(
        method="nonlinear", n_points=n, parameters=dict(zip(names, map(float, p))), std=std,
        per_point=[], residual_rms_m=float(np.sqrt(np.mean(resid ** 2))), condition_number=cond,
        offsets={f"q{j + 1}": float(dq[j]) for j in free}, offsets_std=off_std,
        residuals=resid, covariance=None if cov is None else _symmetric(cov[:npar, :npar]), warnings=warnings)


def _symmetric(cov: np.ndarray | None) -> np.ndarray | None:
    """``cov`` made exactly symmetric (an inverse of a symmetric matrix is so only to rounding)."""
    return None if cov is None else 0.5 * (np.asarray(cov, dtype=float) + np.asarray(cov, dtype=float).T)
