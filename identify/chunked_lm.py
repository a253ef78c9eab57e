"""Levenberg-Marquardt for problems with many rows and few unknowns, in memory linear in a chunk.

The nonlinear identification has three rows per measured pose and at most seven unknowns. A
solver that holds the whole Jacobian (MINPACK's ``lm``: the rows x unknowns matrix, its QR
workspace and copies) needs about 1 GB for 10^6 poses. Here the Jacobian is never stored: each
pass over the rows folds chunks of ``[J | r]`` into the triangular factor of a QR decomposition
(``R`` of ``[R; J_chunk | r_chunk]``, at most (unknowns + 1) rows), which carries everything a
Gauss-Newton or Levenberg-Marquardt step needs — ``R`` has the singular values of ``J``, and its
last column is ``Q^T r`` — with the accuracy of a QR of the whole matrix (no normal equations).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, cast

import numpy as np

#: rows x unknowns chunk -> (residuals (rows,), Jacobian (rows, unknowns)) for one x
ChunkFn = Callable[[np.ndarray], Iterable[tuple[np.ndarray, np.ndarray]]]


@dataclass(frozen=True)
class Linearised:
    """One pass over the rows at ``x``: ``R`` (k x k) with ``J^T J = R^T R``, ``qtr``
    (``Q^T r``, k), the cost ``r . r`` and the number of rows."""

    x: np.ndarray
    R: np.ndarray
    qtr: np.ndarray
    cost: float
    rows: int


def linearise(chunks: ChunkFn, x: np.ndarray) -> Linearised:
    """Fold every chunk of ``chunks(x)`` into the QR factor of ``[J | r]``."""
    k = len(x)
    acc = np.zeros((0, k + 1))
    cost, rows = 0.0, 0
    for r, J in chunks(x):
        r = np.asarray(r, dtype=float).ravel()
        J = np.asarray(J, dtype=float).reshape(len(r), k)
        acc = cast(np.ndarray, np.linalg.qr(np.vstack([acc, np.column_stack([J, r])]), mode="r"))
        cost += float(r @ r)
        rows += len(r)
    R = np.zeros((k + 1, k + 1))
    R[:acc.shape[0]] = acc                        # fewer rows than unknowns: the missing ones are zero
    return Linearised(np.array(x, dtype=float), R[:k, :k], R[:k, k], cost, rows)


def solve(chunks: ChunkFn, x0, *, max_passes: int = 200, rtol: float = 1e-15) -> Linearised:
    """Minimise ``sum r^2`` from ``x0`` (Levenberg-Marquardt with Marquardt's scaling by the
    Jacobian's column norms); returns the linearisation at the answer (its ``R`` gives the
    covariance ``inv(R^T R)`` and the condition number). Stops when a step changes neither ``x``
    nor the cost by more than ``rtol`` (relative), or after ``max_passes`` passes over the rows."""
    cur = linearise(chunks, np.asarray(x0, dtype=float))
    lam = 1e-3
    for _ in range(max_passes):
        k = len(cur.x)
        scale = np.maximum(np.linalg.norm(cur.R, axis=0), 1e-300)     # column norms of J
        lhs = np.vstack([cur.R, np.sqrt(lam) * np.diag(scale)])
        rhs = np.concatenate([-cur.qtr, np.zeros(k)])
        step = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        trial = linearise(chunks, cur.x + step)
        if np.isfinite(trial.cost) and trial.cost <= cur.cost:
            small = (np.linalg.norm(step) <= rtol * (np.linalg.norm(cur.x) + rtol)
                     or cur.cost - trial.cost <= rtol * cur.cost)
            cur, lam = trial, max(lam / 10.0, 1e-12)
            if small:
                break
        else:
            lam *= 10.0
            if lam > 1e12:                           # no step lowers the cost: a minimum
                break
    return cur
