"""The paper's per-point method (eqs. 5 and 8), on the symbolic regressor.

Per measured pose, one parameter comes from one coordinate combination, then a 3 x 3 linear
solve with the all-zero-pose TCP_x measurement gives the other three:

- ``rrr``: ``o1 = x sin(t1) - y cos(t1)`` (the TCP's orthogonal distance to joint 1's x axis),
  then rows [TCP_x, TCP_x(0,0,0), TCP_z] for l1, l2, l3 (eq. 5).
- ``rrp``: ``l4 = z - d3``, then rows [TCP_x, TCP_y, TCP_x(0,0,0)] for l1, l2, l3 (eq. 8).

Each family's module holds its recipe (``family.per_point``).

Each pose's parameters are reported; the result's parameters are their mean, its std the
standard error of that mean (when there are >= 2 poses).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

from .methods import Identification
from .regressor import regressor_for

if TYPE_CHECKING:
    from armtwin.urdf import Family

__all__ = ["per_point", "per_point_condition", "SINGULAR_LIMIT"]

# A per-pose 3 x 3 system with a larger condition number cannot be solved meaningfully.
SINGULAR_LIMIT = 1e8

def _recipe(family):
    """The family's per-point recipe (``family.per_point``), or one clear error."""
    if family.per_point is None:
        raise ArmtwinError(f"per-point has no recipe for family {family.name!r} (the paper gives eqs. 5 and 8 "
                           f"for rrr and rrp only); use --method lstsq")
    return family.per_point


def per_point_condition(family: "Family", q: ArrayLike) -> np.ndarray:
    """Condition number (N,) of each pose's 3 x 3 per-point system (inf when singular)."""
    reg = regressor_for(family)
    k, rows = _recipe(family).isolated, _recipe(family).rows
    others = [i for i in range(len(family.param_names)) if i != k]
    zrow, _ = reg.zero_x_row()
    Y = reg.Y(np.atleast_2d(np.asarray(q, float)))
    M = np.stack([np.broadcast_to(zrow[others], (len(Y), len(others))) if isinstance(r, str) else Y[:, r][:, others]
                  for r in rows], axis=1)
    with np.errstate(all="ignore"):
        c = np.linalg.cond(M) if len(M) else np.zeros(0)
    return np.where(np.isfinite(c), c, np.inf)


def per_point(family: "Family", q: ArrayLike, tcp: ArrayLike, zero_x: float | None) -> Identification:
    """Per-pose parameters (the paper's Tables 2b / 3b) and their mean."""
    recipe = _recipe(family)
    if zero_x is None:
        raise ArmtwinError("per-point needs the all-zero-pose TCP_x measurement; give it with "
                           "--zero-x METRES (zero_x=...)")
    reg = regressor_for(family)
    names = tuple(family.param_names)
    k, coef_of, rows = recipe.isolated, recipe.coef, recipe.rows
    others = [i for i in range(len(names)) if i != k]
    zrow, zconst = reg.zero_x_row()
    q, tcp = np.asarray(q, dtype=float), np.asarray(tcp, dtype=float)
    Y, c = reg.Y(q), reg.c(q)                                    # (N, 3, P), (N, 3)
    # the isolated parameter from one coordinate combination per pose
    coef = np.array([coef_of(qi) for qi in q], dtype=float).reshape(len(q), 3)
    iso = np.einsum("ni,nij->nj", coef, Y)
    target = np.zeros(len(names))
    target[k] = 1.0
    wrong = ~np.all(np.abs(iso - target) <= 1e-12 + 1e-5 * np.abs(target), axis=1)
    if wrong.any():
        raise ArmtwinError(f"per-point recipe of family {family.name!r} does not isolate "
                           f"{names[k]} at pose {int(np.argmax(wrong)) + 1}; use --method lstsq")
    pk = np.einsum("ni,ni->n", coef, tcp - c)
    # then the others from a 3 x 3 system per pose: the rows the recipe names
    M = np.empty((len(q), len(rows), len(others)))
    rhs = np.empty((len(q), len(rows)))
    for j, r in enumerate(rows):
        if isinstance(r, str):          # "zero": the all-zero pose's TCP_x row
            M[:, j] = zrow[others]
            rhs[:, j] = float(zero_x) - zconst - zrow[k] * pk
        else:
            M[:, j] = Y[:, r][:, others]
            rhs[:, j] = tcp[:, r] - c[:, r] - Y[:, r, k] * pk
    with np.errstate(all="ignore"):
        conds = np.linalg.cond(M) if len(q) else np.zeros(0)
    bad = ~np.isfinite(conds) | (conds > SINGULAR_LIMIT)
    if bad.any():
        i = int(np.argmax(bad))
        raise ArmtwinError(
            f"per-point: pose {i + 1} (q = {np.array2string(q[i], precision=4)}) gives a "
            f"singular 3x3 system (condition number {conds[i]:.3g}); drop it or use "
            f"--method lstsq")
    per = np.empty((len(q), len(names)))
    per[:, k] = pk
    per[:, others] = np.linalg.solve(M, rhs[..., None])[..., 0]
    P = per
    mean = P.mean(axis=0)
    std, cov = {}, None
    if len(P) >= 2:
        std = dict(zip(names, map(float, P.std(axis=0, ddof=1) / np.sqrt(len(P)))))
        cov = np.atleast_2d(np.cov(P.T, ddof=1)) / len(P)     # the covariance of the mean
    resid = tcp - reg.tcp(q, mean)
    return Identification(
        method="per-point", n_points=len(q), parameters=dict(zip(names, map(float, mean))),
        std=std, per_point=[dict(zip(names, map(float, p))) for p in P],
        residual_rms_m=float(np.sqrt(np.mean(resid ** 2))), condition_number=float(conds.max()),
        residuals=resid, covariance=cov)
