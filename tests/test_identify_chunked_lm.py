"""The chunked Levenberg-Marquardt of the nonlinear identification (pure numpy; seeded)."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import pytest
import scipy.optimize

from armtwin.identify.chunked_lm import linearise, solve


def _chunked(fun, jac, rows: int, size: int):
    def chunks(x):
        r, J = fun(x), jac(x)
        for i in range(0, rows, size):
            yield r[i:i + size], J[i:i + size]
    return chunks


@pytest.mark.parametrize("size", [1, 7, 1000])
def test_the_factor_carries_the_jacobian_whatever_the_chunks(size):
    rng = np.random.default_rng(3)
    J, r = rng.normal(size=(200, 5)), rng.normal(size=200)
    lin = linearise(_chunked(lambda x: r, lambda x: J, 200, size), np.zeros(5))
    np.testing.assert_allclose(lin.R.T @ lin.R, J.T @ J, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(np.linalg.svd(lin.R, compute_uv=False), np.linalg.svd(J, compute_uv=False), rtol=1e-12)
    # the Gauss-Newton step from R and Q^T r is the least-squares solution of J dx = -r
    np.testing.assert_allclose(np.linalg.solve(lin.R, -lin.qtr), np.linalg.lstsq(J, -r, rcond=None)[0], rtol=1e-10)
    assert lin.cost == pytest.approx(float(r @ r)) and lin.rows == 200


def test_fewer_rows_than_unknowns_leave_zero_rows():
    lin = linearise(_chunked(lambda x: np.ones(2), lambda x: np.eye(2, 4), 2, 1), np.zeros(4))
    assert lin.R.shape == (4, 4) and np.all(lin.R[2:] == 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_nonlinear_fit_agrees_with_minpack(seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 3.0, 500)
    truth = np.array([2.0, -1.3, 0.7, 0.4])
    model = lambda x: x[0] * np.exp(x[1] * t) + x[2] * np.sin(3 * t + x[3])    # noqa: E731
    y = model(truth) + rng.normal(0.0, 0.01, t.size)

    def fun(x) -> np.ndarray:
        return model(x) - y

    def jac(x) -> np.ndarray:
        return np.column_stack([np.exp(x[1] * t), x[0] * t * np.exp(x[1] * t), np.sin(3 * t + x[3]),
                                x[2] * np.cos(3 * t + x[3])])

    x0 = truth + rng.normal(0.0, 0.2, 4)
    # (scipy has no stubs: its signature types jac by its default, a string)
    ref = scipy.optimize.least_squares(fun, x0, jac=cast(Any, jac), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    got = solve(_chunked(fun, jac, t.size, 64), x0)
    assert got.cost == pytest.approx(2 * ref.cost, rel=1e-9)         # scipy reports half the sum
    np.testing.assert_allclose(got.x, ref.x, rtol=1e-7, atol=1e-9)
