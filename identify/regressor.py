"""Regressors derived from a family's symbolic forward kinematics.

Both robot families' TCP position is linear (affine) in the length parameters::

    base2tcp(q, p) = Y(q) @ p + c(q)

with ``Y(q) = d base2tcp / d p`` exact and ``c(q)`` the part that no length multiplies (for
``rrp`` the linear axis' displacement ``d3`` in TCP_z; zero for ``rrr``). Both are derived with
sympy from ``family.tcp_expr`` and lambdified once per family (cached).

For the nonlinear method (joint zero offsets) the Jacobian with respect to the joints,
``d base2tcp / d q`` (3 x 3, depends on p), is lambdified as well.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

if TYPE_CHECKING:
    from armtwin.urdf import Family

__all__ = ["Regressor", "regressor_for"]


def _lambdify_matrix(symbols, matrix: sp.Matrix) -> Callable[..., np.ndarray]:
    """Return ``f(*args) -> (..., rows, cols)`` evaluating ``matrix`` entry by entry.

    Entries are lambdified separately so that constant entries (0, 1) broadcast to the shape
    of the inputs, which a plain ``sympy.lambdify`` of a Matrix does not do.
    """
    rows, cols = matrix.shape
    funcs = [[sp.lambdify(symbols, matrix[i, j], "numpy") for j in range(cols)]
             for i in range(rows)]

    def evaluate(*args):
        arrays = [np.asarray(a, dtype=float) for a in args]
        shape = np.broadcast_shapes(*(a.shape for a in arrays))
        out = np.empty(shape + (rows, cols))
        for i in range(rows):
            for j in range(cols):
                out[..., i, j] = np.broadcast_to(np.asarray(funcs[i][j](*arrays), float), shape)
        return out

    return evaluate


@dataclass(frozen=True)
class Regressor:
    """Lambdified regressor of one family: ``base2tcp = Y(q) @ p + c(q)``."""

    family_name: str
    param_names: tuple[str, ...]
    _y: Callable[..., np.ndarray]
    _c: Callable[..., np.ndarray]
    _jq: Callable[..., np.ndarray]
    #: the family's joints (the last axis of every q)
    n_joints: int

    def Y(self, q: ArrayLike) -> np.ndarray:
        """Regressor ``d base2tcp / d p``: q (..., n) -> (..., 3, n_params)."""
        q = np.asarray(q, dtype=float)
        return self._y(*np.moveaxis(q, -1, 0))

    def c(self, q: ArrayLike) -> np.ndarray:
        """Length-free part of the TCP: q (..., n) -> (..., 3)."""
        q = np.asarray(q, dtype=float)
        return self._c(*np.moveaxis(q, -1, 0))[..., 0]

    def tcp(self, q: ArrayLike, p: ArrayLike) -> np.ndarray:
        """base2tcp position from the regressor: q (..., n), p (n_params,) -> (..., 3)."""
        return self.Y(q) @ np.asarray(p, dtype=float) + self.c(q)

    def jac_q(self, q: ArrayLike, p: ArrayLike) -> np.ndarray:
        """``d base2tcp / d q``: q (..., n), p (n_params,) -> (..., 3, n)."""
        q = np.asarray(q, dtype=float)
        p = np.asarray(p, dtype=float)
        return self._jq(*np.moveaxis(q, -1, 0), *p)

    def zero_x_row(self) -> tuple[np.ndarray, float]:
        """The all-zero-pose TCP_x measurement as a row: ``TCP_x(0) = row @ p + const``."""
        q0 = np.zeros(self.n_joints)
        return self.Y(q0)[0].copy(), float(self.c(q0)[0])


_CACHE: dict[tuple[str, str], Regressor] = {}


def regressor_for(family: "Family") -> Regressor:
    """The (cached) regressor of ``family``, derived from ``family.tcp_expr``.

    Raises ArmtwinError if the family's TCP is not affine in its length parameters.
    """
    expr = sp.Matrix(family.tcp_expr)
    key = (family.name, sp.srepr(expr))
    cached = _CACHE.get(key)
    if cached is not None:
        return cached
    q_syms = tuple(family.q_symbols)
    p_syms = tuple(family.p_symbols)
    y_expr = expr.jacobian(sp.Matrix(p_syms))
    if any(sp.simplify(sp.diff(e, s)) != 0 for e in y_expr for s in p_syms):
        raise ArmtwinError(
            f"family {family.name!r}: the TCP is not linear in the lengths "
            f"{', '.join(map(str, p_syms))}; identification expects TCP = Y(q) p + c(q)")
    c_expr = expr.subs({s: 0 for s in p_syms})
    jq_expr = expr.jacobian(sp.Matrix(q_syms))
    reg = Regressor(
        family_name=family.name,
        param_names=tuple(family.param_names),
        _y=_lambdify_matrix(q_syms, y_expr),
        _c=_lambdify_matrix(q_syms, c_expr),
        _jq=_lambdify_matrix(q_syms + p_syms, jq_expr),
        n_joints=len(q_syms),
    )
    _CACHE[key] = reg
    return reg
