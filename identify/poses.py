"""Next poses to measure: greedy D-optimal selection on det(YᵀY) (:func:`greedy_d_optimal`), for a
family's lengths (:func:`suggest_poses`) or a chain's named quantities (:func:`suggest_chain_poses`).

The information matrix starts from the all-zero-pose TCP_x row (always measured) plus the
rows of the poses already measured (``given_q``); each step adds the candidate that
maximises ``det(M + Y_cᵀ Y_c) = det(M) det(I + Y_c M⁻¹ Y_cᵀ)``. A tiny ridge keeps ``M``
invertible while it is still rank deficient (the first picks then fill the missing directions).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from armtwin.errors import ArmtwinError

from .regressor import regressor_for

if TYPE_CHECKING:
    from armtwin.urdf import RobotModel

    from .chain import Identifiability

__all__ = ["greedy_d_optimal", "information_logdet", "lattice", "suggest_chain_poses", "suggest_poses"]


def _rows(family, p_nominal, q, offsets):
    reg = regressor_for(family)
    Y = reg.Y(q)
    if offsets:
        from .methods import free_offsets
        free = free_offsets(family, p_nominal)
        Y = np.concatenate([Y, reg.jac_q(q, np.asarray(p_nominal, float))[..., free]], axis=-1)
    return Y


def information_logdet(family, p_nominal, q, *, zero_x=True, offsets=False) -> float:
    """log det of the information matrix of poses ``q`` (N, 3) (plus the zero-x row)."""
    Y = _rows(family, p_nominal, np.atleast_2d(np.asarray(q, float)), offsets)
    Y = Y.reshape(-1, Y.shape[-1])
    if zero_x:
        z = _rows(family, p_nominal, np.zeros((1, 3)), offsets)[0, :1]
        Y = np.vstack([Y, z])
    sign, logdet = np.linalg.slogdet(Y.T @ Y)
    return float(logdet) if sign > 0 else float("-inf")


def suggest_poses(family, p_nominal, candidates_q, k, *, given_q=None, offsets=False):
    """Indices (k,) into ``candidates_q`` (M, 3) of the poses that most improve the fit.

    Greedy D-optimal: maximise det(YᵀY) of the zero-pose row, the ``given_q`` poses and the
    picked ones. ``offsets=True`` designs for the nonlinear method (lengths plus joint zero
    offsets, linearised at ``p_nominal``).
    """
    cand = np.asarray(candidates_q, dtype=float)
    if cand.ndim != 2 or cand.shape[1] != 3:
        raise ArmtwinError(f"candidate joint states must be an (M, 3) array; got {cand.shape}")
    k = int(k)
    if k < 1:
        raise ArmtwinError(f"the number of poses to suggest must be >= 1; got {k}")
    if k > len(cand):
        raise ArmtwinError(f"cannot pick {k} poses from {len(cand)} collision-free candidates; "
                           f"expected at most {len(cand)} (use more --bins)")
    Yc = _rows(family, p_nominal, cand, offsets)            # (M, 3, n)
    M = _rows(family, p_nominal, np.zeros((1, 3)), offsets)[0, :1]
    M = M.T @ M
    if given_q is not None and len(given_q):
        Yg = _rows(family, p_nominal, np.atleast_2d(np.asarray(given_q, float)), offsets)
        M = M + np.einsum("mij,mik->jk", Yg, Yg)
    return greedy_d_optimal(Yc, k, M)


def greedy_d_optimal(rows: object, k: int, prior: object = None) -> np.ndarray:
    """Indices (k,) of the candidates whose rows (M, r, n) most increase ``det(prior + sum Y^T Y)``,
    picked greedily: each step adds the candidate maximising ``det(I + Y M^-1 Y^T)``. A tiny ridge
    keeps ``M`` invertible while it is still rank deficient (the first picks fill the missing
    directions). ``prior``: the information (n, n) of what is measured already (default zero)."""
    Yc = np.asarray(rows, dtype=float)
    m, r, n = Yc.shape
    M = np.zeros((n, n)) if prior is None else np.array(prior, dtype=float)
    scale = float(np.mean(np.einsum("mij,mij->m", Yc, Yc))) / n
    ridge = 1e-8 * (scale if scale > 0 else 1.0)
    chosen: list[int] = []
    available = np.ones(m, dtype=bool)
    for _ in range(int(k)):
        Minv = np.linalg.inv(M + ridge * np.eye(n))
        G = np.eye(r)[None] + np.einsum("mij,jk,mlk->mil", Yc, Minv, Yc)
        sign, gain = np.linalg.slogdet(G)
        gain = np.where((sign > 0) & available, gain, -np.inf)
        best = int(np.argmax(gain))
        chosen.append(best)
        available[best] = False
        M = M + Yc[best].T @ Yc[best]
    return np.asarray(chosen, dtype=np.int64)


def suggest_chain_poses(model: "RobotModel", candidates_q: object, k: int, *,
                        parameters: "Sequence[str] | None" = None, given_q: object = None,
                        identifiability: "Identifiability | None" = None) -> np.ndarray:
    """Indices (k,) into ``candidates_q`` (M, nq) of the poses that best determine a chain's
    identifiable parameters (greedy D-optimal on :func:`armtwin.identify.chain.chain_regressor`
    at the nominal ``model``; ``parameters``/``identifiability`` as for ``identify_chain``;
    ``given_q``: poses measured already)."""
    from .chain import analyse_identifiability, chain_regressor

    cand = np.asarray(candidates_q, dtype=float)
    if cand.ndim != 2 or cand.shape[1] != model.nq:
        raise ArmtwinError(f"candidate joint states must be an (M, {model.nq}) array; got {cand.shape}")
    k = int(k)
    if k < 1:
        raise ArmtwinError(f"the number of poses to suggest must be >= 1; got {k}")
    if k > len(cand):
        raise ArmtwinError(f"cannot pick {k} poses from {len(cand)} candidates; expected at most {len(cand)}")
    ident = identifiability or analyse_identifiability(model, parameters)
    names = ident.identifiable
    prior = None
    given = None if given_q is None else np.atleast_2d(np.asarray(given_q, dtype=float))
    if given is not None and given.size:
        Yg = chain_regressor(model, given, names)
        prior = np.einsum("mij,mik->jk", Yg, Yg)
    return greedy_d_optimal(chain_regressor(model, cand, names), k, prior)


def lattice(lower, upper, bins) -> np.ndarray:
    """All states of a regular joint lattice: ``bins`` values per joint (one number, or one per
    joint) from lower to upper (inclusive), (prod(bins), n), joint 1 slowest."""
    lower = np.atleast_1d(np.asarray(lower, dtype=float))
    upper = np.atleast_1d(np.asarray(upper, dtype=float))
    n = len(lower)
    b = np.broadcast_to(np.asarray(bins, dtype=int), (n,))
    for j in range(n):
        if b[j] < 2:
            raise ArmtwinError(f"bins must be >= 2 per joint; got {b[j]} for joint {j + 1}")
    axes = [np.linspace(lower[j], upper[j], b[j]) for j in range(n)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, n)
