"""Online identification of a robot's calibration parameters from TCP observations
``(q, tcp, sigma, t)`` while the arm works: :class:`OnlineEstimator`, a model's rows fed to the
recursive least squares of :mod:`.rls` (square-root information form, outlier gate, warm-up
screening, forgetting — read its docstring).

The model is anything with ``param_names``, ``Y(q) -> (3, n)`` and ``c(q) -> (3,)`` of
``base2tcp(q) = Y(q) @ p + c(q)``: a family's :func:`~armtwin.identify.regressor_for`, or a URDF
chain's named origin components. ``zero_x`` (the all-zero pose's TCP_x, as batch identify's
``--zero-x``) is a pinned row weighted like batch's: ``1 / mean(sigma_x)`` of the accepted
observations. The per-pose invariant a measurement file is checked with (``o1``, ``l4``) is no
part of ``identify``; on a stream the gate plays its role (another robot's data fails the test).

Equal to batch: without forgetting, after every sample, ``p``, ``covariance``,
``condition_number`` and ``residual_rms()`` equal those of ``identify(family, q, tcp,
zero_x=..., sigma=..., method="lstsq")`` over the accepted observations (tests/test_online.py).
"""
from __future__ import annotations

import math
from typing import Any, Protocol, Sequence

import numpy as np

from armtwin.errors import ArmtwinError

from .methods import CONDITION_LIMIT, Identification
from .rls import GATE_SIGMAS, WARMUP, MoveVerdict, NextPose, OnlineUpdate, RecursiveLeastSquares

__all__ = ["AffineModel", "OnlineEstimator"]


def _vec(values, what: str) -> np.ndarray:
    a = np.asarray(values, dtype=float).reshape(-1)
    if not np.all(np.isfinite(a)):
        raise ArmtwinError(f"{what} must be finite numbers; got {np.array2string(a, precision=6)}")
    return a


class AffineModel(Protocol):
    """What :class:`OnlineEstimator` needs of a model: ``base2tcp(q) = Y(q) @ p + c(q)``
    (:class:`~armtwin.identify.Regressor` is one; a URDF chain's model another)."""

    @property
    def param_names(self) -> tuple[str, ...]: ...
    def Y(self, q: Any) -> np.ndarray: ...
    def c(self, q: Any) -> np.ndarray: ...


class OnlineEstimator:
    """Recursive least squares of a model's parameters from TCP observations ``(q, tcp, sigma, t)``.

    ``model``: ``param_names``, ``Y(q) -> (3, n)``, ``c(q) -> (3,)`` (``regressor_for(family)``);
    ``zero_x``: the measured TCP_x at the all-zero pose (m), pinned like batch identify's zero-x
    row (the model needs ``zero_x_row()``); the other options go to :class:`RecursiveLeastSquares`.
    """

    def __init__(self, model: AffineModel, *, zero_x: float | None = None, zero_x_sigma: float | None = None,
                 prior: Sequence[float] | np.ndarray | dict[str, float] | None = None,
                 prior_std: Sequence[float] | np.ndarray | dict[str, float] | float | None = None,
                 forget: float = 1.0, gate_sigmas: float | None = GATE_SIGMAS, warmup: int = WARMUP,
                 cond_limit: float = CONDITION_LIMIT):
        self.model = model
        self.names = tuple(model.param_names)
        self.rls = RecursiveLeastSquares(self.names, prior=self._vector(prior, "prior"),
                                         prior_std=self._vector(prior_std, "prior_std"), forget=forget,
                                         gate_sigmas=gate_sigmas, warmup=warmup, cond_limit=cond_limit)
        self.zero_x = None if zero_x is None else float(zero_x)
        if zero_x is not None:
            zrow = getattr(model, "zero_x_row", None)
            if zrow is None:
                raise ArmtwinError("zero_x needs a model with zero_x_row() (the all-zero pose's TCP_x row)")
            row, const = zrow()
            self.rls.pin("zero_x", row, float(zero_x) - float(const), sigma=zero_x_sigma, like_row=0)
        self.updates = 0

    def _vector(self, v: Any, what: str) -> Any:
        """A ``{name: value}`` mapping as an array in ``names`` order; anything else as it is."""
        if v is None or not isinstance(v, dict):
            return v
        missing = [k for k in self.names if k not in v]
        if missing:
            raise ArmtwinError(f"{what} lacks {', '.join(missing)}; expected values for {', '.join(self.names)}")
        return np.array([float(v[k]) for k in self.names])

    def rows(self, q: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The model's ``(Y(q) (3, n), c(q) (3,))`` at one joint state."""
        qa = _vec(q, "joint state q")
        return np.asarray(self.model.Y(qa), dtype=float), np.asarray(self.model.c(qa), dtype=float).reshape(-1)

    def add(self, q: Sequence[float] | np.ndarray, tcp: Sequence[float] | np.ndarray,
            sigma: float | Sequence[float] | np.ndarray | None, t: float = math.nan) -> OnlineUpdate:
        """One observation: joints ``q``, measured TCP (3,) m in the base frame, its standard
        error (scalar or per axis, m) and time stamp ``t`` (s)."""
        if sigma is None:
            raise ArmtwinError("a TCP observation needs its standard error sigma (m); got None (give the TCP "
                               "source a default sigma)")
        Y, c = self.rows(q)
        xyz = _vec(tcp, "measured TCP")
        if xyz.shape != c.shape:
            raise ArmtwinError(f"the measured TCP must have {c.size} values (x, y, z in m); got {xyz.size}")
        self.updates += 1
        return self.rls.add(Y, xyz - c, sigma, t)

    # views ------------------------------------------------------------------------------------
    def snapshot(self, t: float = math.nan) -> OnlineUpdate:
        """The estimator now (verdict ``"state"``): for a status line between samples."""
        return self.rls.snapshot(t)

    @property
    def p(self) -> np.ndarray | None:
        return self.rls.p

    @property
    def parameters(self) -> dict[str, float] | None:
        p = self.rls.p
        return None if p is None else dict(zip(self.names, map(float, p)))

    @property
    def covariance(self) -> np.ndarray | None:
        return self.rls.covariance

    @property
    def std(self) -> dict[str, float] | None:
        s = self.rls.std
        return None if s is None else dict(zip(self.names, map(float, s)))

    @property
    def condition_number(self) -> float:
        return self.rls.condition_number

    @property
    def identifiable(self) -> bool:
        return self.rls.identifiable

    def effect_rows(self, configurations_q: np.ndarray) -> np.ndarray:
        """``Y(q)`` (K, 3, n) of joint states (K, nq)."""
        Q = np.atleast_2d(np.asarray(configurations_q, dtype=float))
        return np.stack([self.rows(q)[0] for q in Q])

    def next_pose(self, candidates_q: np.ndarray, *, sigma: float | Sequence[float] | None = None) -> NextPose:
        """The candidate joint state (of (M, nq)) whose measurement would raise ``log det`` of the
        information most (D-optimal increment); ``sigma``: its expected standard error (default:
        the mean of the accepted observations', per axis)."""
        rows = self.effect_rows(candidates_q)
        sig = self.rls.mean_sigma(rows.shape[1]) if sigma is None else np.asarray(sigma, dtype=float)
        g = self.rls.gains(rows, sig)
        i = int(np.argmax(g))
        return NextPose(i, float(g[i]), g)

    def moved(self, reference: Sequence[float] | np.ndarray | dict[str, float], configurations_q: np.ndarray, *,
              sigmas: float = 3.0, tcp_m: float = 0.001) -> MoveVerdict:
        """:meth:`RecursiveLeastSquares.moved` with the TCP effect over ``configurations_q`` (K, nq)."""
        ref = self._vector(reference, "reference")
        return self.rls.moved(np.asarray(ref, dtype=float), self.effect_rows(configurations_q), sigmas=sigmas,
                              tcp_m=tcp_m)

    def to_identification(self, *, family: str = "", robot: str | None = None) -> Identification:
        """The estimate as an :class:`~armtwin.identify.Identification` (method ``"online"``), for
        ``write_params`` / ``rewrite_urdf``. Raises ArmtwinError when not identifiable."""
        rls = self.rls
        p, cov = rls.p, rls.covariance
        if p is None or cov is None or not rls.identifiable:
            raise ArmtwinError(f"the online estimate is not identifiable yet (rank {rls.rank} of {rls.n_params}, "
                               f"condition number {rls.condition_number:.3g}); expected more distinct poses")
        return Identification(
            method="online", n_points=rls.n_accepted, parameters=dict(zip(self.names, map(float, p))),
            std=dict(zip(self.names, map(float, np.sqrt(np.diag(cov))))), per_point=[],
            residual_rms_m=rls.residual_rms(), condition_number=rls.condition_number, family=family, robot=robot,
            covariance=cov)
