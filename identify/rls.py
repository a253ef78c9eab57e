"""Recursive least squares over named parameters, in square-root information form.

Every observation gives ``m`` linear rows ``rows @ p = rhs`` with per-row standard errors
``sigma`` (a TCP measurement: ``m = 3``, ``rows = Y(q)``, ``rhs = tcp - c(q)``;
:mod:`.online` builds them from a model). :class:`RecursiveLeastSquares` takes the parameter
names and such rows — never a family — so a URDF chain's named origin components feed it alike.

**Square-root information form.** The state is the upper-triangular factor ``S`` of the weighted,
augmented data ``[A | b]`` (``SᵀS = [A b]ᵀ[A b]``); a sample is folded in by one Householder QR
of ``[√λ S; new rows]`` ((n + 1 + m) x (n + 1)), so the information stays symmetric positive
semi-definite by construction and the solve ``R p = z`` is as well conditioned as a batch QR
``lstsq`` (no normal equations, no ``P`` update). The covariance is ``R⁻¹R⁻ᵀ``, the condition
number that of ``R`` (the weighted regressor's), ``S[n, n]²`` the weighted residual sum of squares.
Rows measured once (the zero-x row) are *pinned*: stacked onto ``S`` at each solve with their
current weight.

**Start.** Without a prior the estimate exists once the information is full rank (relative
singular-value tolerance 1e-9, as batch identify). With a prior (``prior`` values and
``prior_std``: rows ``p_i = prior_i`` of weight ``1/std_i``; an infinite std leaves that
parameter free) there is an estimate from the first sample, no longer the batch answer.

**Outliers.** A sample is tested before it is folded in: the innovation ``ν`` (weighted) with its
predicted covariance ``S_ν = I + A P Aᵀ / λ`` gives ``χ² = νᵀ S_ν⁻¹ ν`` with ``m`` degrees of
freedom; it is rejected (counted, never absorbed) above :func:`chi2_threshold` of
``gate_sigmas`` — the quantile of the same tail probability as a two-sided normal deviation of
that many sigmas (5 sigmas, m = 3: χ² > 31.8). Without a prior there is nothing to test the first
samples against, so the first ``warmup`` observations are held and screened together: the
deleted-residual χ² of each against all the others (``eᵢᵀ (I - Hᵢᵢ)⁻¹ eᵢ``, the hat matrix's
block), the worst above the threshold rejected, until all pass; an observation whose removal would
leave the rest rank deficient cannot be tested and waits for more samples (after
:data:`WARMUP_LIMIT` held observations the rest are taken unscreened, counted in
``n_unscreened``). Held observations are in the estimate meanwhile.

**Forgetting.** ``forget=λ < 1`` multiplies all earlier information (prior and pinned rows
included) by ``λ`` at every accepted sample: a memory of ``1/(1-λ)`` samples; a parameter
drifting at a constant rate is followed with a lag of ``λ/(1-λ)`` sample intervals
(docs/identify.md gives the measured figure).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg
from scipy.special import chdtrc, chdtri, erfc, erfcinv

from armtwin.errors import ArmtwinError

from .methods import CONDITION_LIMIT

__all__ = ["GATE_SIGMAS", "MoveVerdict", "NextPose", "OnlineUpdate", "RecursiveLeastSquares", "WARMUP",
           "WARMUP_LIMIT", "chi2_threshold", "equivalent_sigmas"]

#: default outlier gate, in sigmas of the equivalent two-sided normal test
GATE_SIGMAS = 5.0
#: observations held and screened together before the gate takes over (no prior)
WARMUP = 6
#: held observations after which the unscreenable rest is taken as it is
WARMUP_LIMIT = 1000
#: a singular value below this fraction of the largest counts as zero (as batch identify)
RANK_RTOL = 1e-9
#: a held observation whose ``I - H_ii`` has a smallest eigenvalue below this is not testable
_LEVERAGE_TOL = 1e-8


def chi2_threshold(sigmas: float, df: int) -> float:
    """The χ² value (``df`` degrees of freedom) exceeded with the probability of a two-sided
    normal deviation beyond ``sigmas`` (``df=1``: ``sigmas**2``)."""
    return float(chdtri(df, erfc(float(sigmas) / math.sqrt(2.0))))


def equivalent_sigmas(chi2: float, df: int) -> float:
    """The inverse of :func:`chi2_threshold`: how many sigmas of a two-sided normal test are as
    improbable as ``chi2`` with ``df`` degrees of freedom (``sqrt(chi2)`` where the tail
    probability underflows)."""
    tail = float(chdtrc(df, float(chi2)))
    if tail <= 1e-300:
        return math.sqrt(max(float(chi2), 0.0))
    return float(math.sqrt(2.0) * erfcinv(tail))


@dataclass(frozen=True)
class OnlineUpdate:
    """The estimator after one sample.

    ``verdict``: ``"accepted"``, ``"outlier"`` (tested and rejected; nothing folded in) or
    ``"held"`` (a warm-up observation, in the estimate, screened once enough are in).
    ``chi2``/``threshold``: its gate test (NaN when not tested). ``p``/``covariance``: the
    estimate (m, m²) in ``names`` order, None before the information is full rank.
    ``identifiable``: full rank and condition number below the limit (batch identify's test).
    ``rejected_t``: time stamps of the observations rejected at this step (a warm-up screening
    may reject earlier ones).
    """

    t: float
    verdict: str
    chi2: float
    threshold: float
    names: tuple[str, ...]
    p: np.ndarray | None
    covariance: np.ndarray | None
    condition_number: float
    identifiable: bool
    n_accepted: int
    n_rejected: int
    n_held: int
    rejected_t: tuple[float, ...] = ()

    @property
    def accepted(self) -> bool:
        """True when this sample is in the estimate (accepted or held)."""
        return self.verdict != "outlier"

    @property
    def std(self) -> np.ndarray | None:
        """Standard errors (m) in ``names`` order, or None."""
        return None if self.covariance is None else np.sqrt(np.diag(self.covariance))

    @property
    def parameters(self) -> dict[str, float] | None:
        """The estimate as ``{name: value}``, or None."""
        return None if self.p is None else dict(zip(self.names, map(float, self.p)))


@dataclass(frozen=True)
class MoveVerdict:
    """Whether the estimate has moved far enough from ``reference`` to act on (swap the twin).

    ``sigmas``: the Mahalanobis distance ``‖R (p - reference)‖`` as equivalent normal sigmas
    (:func:`equivalent_sigmas` with n degrees of freedom); ``tcp_effect_m``: the largest TCP
    change ``‖Y(q) (p - reference)‖`` over the configurations asked about.
    """

    moved: bool
    sigmas: float
    tcp_effect_m: float
    condition_number: float
    identifiable: bool
    reason: str


@dataclass(frozen=True)
class NextPose:
    """The most informative candidate: its ``index``, its ``gain`` (the increase of
    ``log det`` of the information, nats) and every candidate's ``gains``."""

    index: int
    gain: float
    gains: np.ndarray


@dataclass
class _Held:
    """A warm-up observation: weighted and unweighted augmented rows, its sample index."""

    t: float
    k: int
    aug_w: np.ndarray
    aug_u: np.ndarray
    sigma: np.ndarray


@dataclass
class _Pin:
    row: np.ndarray
    rhs: float
    sigma: float | None
    like_row: int
    k: int


@dataclass
class _Solution:
    R: np.ndarray
    z: np.ndarray
    rss: float
    p: np.ndarray | None
    cov: np.ndarray | None
    cond: float
    rank: int


def _qr_r(stack: np.ndarray, cols: int) -> np.ndarray:
    """The (cols x cols) triangular factor of ``stack`` (rows >= cols)."""
    r: np.ndarray = np.asarray(np.linalg.qr(stack, mode="r"))
    return r[:cols]


def _finite(a: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise ArmtwinError(f"{what} must be finite numbers; got {np.array2string(a, precision=6)}")
    return a


class RecursiveLeastSquares:
    """Recursive least squares over the parameters ``names`` in square-root information form
    (module docstring). Feed it with :meth:`add`; read ``p``, ``covariance``, ``condition_number``.
    """

    def __init__(self, names: Sequence[str], *, prior: Sequence[float] | np.ndarray | None = None,
                 prior_std: Sequence[float] | np.ndarray | float | None = None, forget: float = 1.0,
                 gate_sigmas: float | None = GATE_SIGMAS, warmup: int = WARMUP,
                 cond_limit: float = CONDITION_LIMIT):
        self.names = tuple(str(n) for n in names)
        n = len(self.names)
        if n == 0 or len(set(self.names)) != n:
            raise ArmtwinError(f"parameter names must be unique and at least one; got {list(self.names)}")
        if not (0.0 < float(forget) <= 1.0):
            raise ArmtwinError(f"the forgetting factor must be in (0, 1] (1: no forgetting); got {forget}")
        if gate_sigmas is not None and not (math.isfinite(gate_sigmas) and gate_sigmas > 0):
            raise ArmtwinError(f"the outlier gate must be a number of sigmas > 0 (or None: no gate); got {gate_sigmas}")
        if int(warmup) < 1:
            raise ArmtwinError(f"warmup must be >= 1 observation; got {warmup}")
        self.forget = float(forget)
        self.gate_sigmas = None if gate_sigmas is None else float(gate_sigmas)
        self.warmup = int(warmup)
        self.cond_limit = float(cond_limit)
        self._S = np.zeros((n + 1, n + 1))          # weighted [A | b]
        self._U = np.zeros((n + 1, n + 1))          # unweighted (measurement units) data rows
        self._ncoord = 0.0                           # data rows so far (decayed)
        self._k = 0                                  # accepted samples (the forgetting clock)
        self._pins: dict[str, _Pin] = {}
        self._sig_sum: dict[int, float] = {}
        self._sig_count: dict[int, int] = {}
        self.has_prior = prior is not None
        if prior is not None:
            mean = _finite(np.asarray(prior, dtype=float).reshape(-1), "prior values")
            if mean.shape != (n,) or prior_std is None:
                raise ArmtwinError(f"a prior needs {n} values and their standard deviations ({', '.join(self.names)}); "
                                   f"got {mean.size} values and std {prior_std}")
            std = np.broadcast_to(np.asarray(prior_std, dtype=float), (n,))
            if np.any(np.isnan(std)) or np.any(std <= 0):
                raise ArmtwinError(f"prior standard deviations must be > 0 (inf: unknown); got {std}")
            w = 1.0 / std
            self._S = _qr_r(np.vstack([self._S, np.hstack([np.diag(w), (w * mean)[:, None]])]), n + 1)
        elif prior_std is not None:
            raise ArmtwinError("prior_std given without prior values; give both or neither")
        self._held: list[_Held] | None = [] if (prior is None and self.gate_sigmas is not None) else None
        self.n_accepted = 0
        self.n_rejected = 0
        self.n_unscreened = 0
        self.rejected_t: list[float] = []
        self._sol: _Solution | None = None

    # --- pinned rows ---------------------------------------------------------------------------
    def pin(self, name: str, row: Sequence[float] | np.ndarray, rhs: float, *, sigma: float | None = None,
            like_row: int = 0) -> None:
        """A measurement taken once (the zero-x row): ``row @ p = rhs`` with standard error
        ``sigma``, or (None) the mean sigma of row ``like_row`` of the accepted observations —
        batch identify's weighting of the zero-x row. It decays with forgetting like an
        observation made now; it is never gated."""
        r = _finite(np.asarray(row, dtype=float).reshape(-1), f"pinned row {name!r}")
        if r.shape != (len(self.names),) or not math.isfinite(float(rhs)):
            raise ArmtwinError(f"pinned row {name!r} must have {len(self.names)} finite values and a finite "
                               f"right-hand side; got {r.size} values and {rhs}")
        if sigma is not None and not (math.isfinite(sigma) and sigma > 0):
            raise ArmtwinError(f"pinned row {name!r}: sigma must be > 0; got {sigma}")
        self._pins[name] = _Pin(r, float(rhs), None if sigma is None else float(sigma), int(like_row), self._k)
        self._sol = None

    # --- state ---------------------------------------------------------------------------------
    @property
    def n_params(self) -> int:
        return len(self.names)

    @property
    def warming_up(self) -> bool:
        """True while the first observations are held for screening (no prior)."""
        return self._held is not None

    def _pin_rows(self) -> list[np.ndarray]:
        out = []
        for pin in self._pins.values():
            sigma = pin.sigma
            if sigma is None:
                count = self._sig_count.get(pin.like_row, 0)
                if count == 0:
                    continue
                sigma = self._sig_sum[pin.like_row] / count
            w = math.sqrt(self.forget ** (self._k - pin.k)) / sigma
            out.append(np.append(pin.row, pin.rhs) * w)
        return out

    def _solve(self) -> _Solution:
        if self._sol is not None:
            return self._sol
        n = self.n_params
        pins = self._pin_rows()
        S = self._S if not pins else _qr_r(np.vstack([self._S, *pins]), n + 1)
        R, z = S[:n, :n], S[:n, n]
        s = np.linalg.svd(R, compute_uv=False)
        smax = float(s[0]) if s[0] > 0 else 1.0
        rank = int(np.sum(s > RANK_RTOL * smax))
        cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
        p = cov = None
        if rank == n:
            # LU of a triangular matrix pivots nothing (zeros below the diagonal): this is back
            # substitution, and far faster than LAPACK's trsm for a 4 x 4 on a busy machine
            r_inv = np.linalg.solve(R, np.eye(n))
            p = np.linalg.solve(R, z)
            cov = r_inv @ r_inv.T
            cov = 0.5 * (cov + cov.T)
        self._sol = _Solution(R, z, float(S[n, n] ** 2), p, cov, cond, rank)
        return self._sol

    @property
    def p(self) -> np.ndarray | None:
        """The estimate in ``names`` order, None before the information is full rank."""
        p = self._solve().p
        return None if p is None else p.copy()

    @property
    def covariance(self) -> np.ndarray | None:
        """The estimate's covariance (the inverse information), None before full rank."""
        cov = self._solve().cov
        return None if cov is None else cov.copy()

    @property
    def std(self) -> np.ndarray | None:
        cov = self._solve().cov
        return None if cov is None else np.sqrt(np.diag(cov))

    @property
    def condition_number(self) -> float:
        """The condition number of the weighted regressor gathered so far (inf: rank deficient)."""
        return self._solve().cond

    @property
    def rank(self) -> int:
        return self._solve().rank

    @property
    def identifiable(self) -> bool:
        """Full rank and condition number below ``cond_limit`` (where batch identify answers)."""
        sol = self._solve()
        return sol.rank == self.n_params and sol.cond < self.cond_limit

    @property
    def information(self) -> np.ndarray:
        """The information matrix ``AᵀA`` (weighted, pins and prior included)."""
        R = self._solve().R
        return R.T @ R

    def residual_rms(self) -> float:
        """RMS of the accepted observations' residuals at the estimate, in measurement units
        (forgetting-weighted; pins and prior excluded); NaN without an estimate."""
        p = self._solve().p
        if p is None or self._ncoord <= 0:
            return math.nan
        r = self._U @ np.append(p, -1.0)
        return math.sqrt(float(r @ r) / self._ncoord)

    def chi2_per_dof(self) -> float:
        """The weighted residual sum of squares per degree of freedom (about 1 when the sigmas
        are right); NaN without redundancy."""
        rows = self._ncoord + len(self._pin_rows()) + (self.n_params if self.has_prior else 0)
        dof = rows - self.n_params
        return self._solve().rss / dof if dof > 0 else math.nan

    def mean_sigma(self, m: int) -> np.ndarray:
        """The mean standard error of rows 0..m-1 of the accepted observations (1 where none)."""
        return np.array([self._sig_sum[j] / self._sig_count[j] if self._sig_count.get(j) else 1.0
                         for j in range(m)])

    def snapshot(self, t: float = math.nan) -> OnlineUpdate:
        """The estimator now, as an :class:`OnlineUpdate` with verdict ``"state"``."""
        return self._report(t, "state")

    def _report(self, t: float, verdict: str, chi2: float = math.nan, threshold: float = math.nan,
                rejected_t: Sequence[float] = ()) -> OnlineUpdate:
        sol = self._solve()
        return OnlineUpdate(
            t=float(t), verdict=verdict, chi2=float(chi2), threshold=float(threshold), names=self.names,
            p=None if sol.p is None else sol.p.copy(), covariance=None if sol.cov is None else sol.cov.copy(),
            condition_number=sol.cond, identifiable=self.identifiable, n_accepted=self.n_accepted,
            n_rejected=self.n_rejected, n_held=0 if self._held is None else len(self._held),
            rejected_t=tuple(float(x) for x in rejected_t))

    # --- samples -------------------------------------------------------------------------------
    def _check(self, rows, rhs, sigma) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        A = np.atleast_2d(np.asarray(rows, dtype=float))
        b = np.asarray(rhs, dtype=float).reshape(-1)
        if A.ndim != 2 or A.shape[1] != self.n_params or b.shape != (A.shape[0],):
            raise ArmtwinError(f"an observation needs rows (m, {self.n_params}) and m right-hand sides; got "
                               f"rows {A.shape} and {b.shape}")
        sig = np.broadcast_to(np.asarray(sigma, dtype=float), b.shape).copy()
        _finite(A, "observation rows")
        _finite(b, "observation values")
        if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
            raise ArmtwinError(f"standard errors sigma must be finite and > 0; got {sig}")
        return A, b, sig

    def _gate(self, A: np.ndarray, b: np.ndarray, sig: np.ndarray) -> tuple[float, float]:
        """(χ², threshold) of a new observation against the current estimate."""
        sol = self._solve()
        assert sol.p is not None and sol.cov is not None and self.gate_sigmas is not None
        aw, bw = A / sig[:, None], b / sig
        nu = bw - aw @ sol.p
        s_nu = np.eye(len(b)) + (aw @ sol.cov @ aw.T) / self.forget
        chi2 = float(nu @ scipy.linalg.cho_solve(scipy.linalg.cho_factor(s_nu), nu))
        return chi2, chi2_threshold(self.gate_sigmas, len(b))

    def _fold(self, aug_w: np.ndarray, aug_u: np.ndarray, sig: np.ndarray) -> None:
        n1 = self.n_params + 1
        root = math.sqrt(self.forget)
        self._S = _qr_r(np.vstack([root * self._S, aug_w]), n1)
        self._U = _qr_r(np.vstack([root * self._U, aug_u]), n1)
        self._ncoord = self.forget * self._ncoord + len(sig)
        self._k += 1
        self._count_sigma(sig, +1)
        self._sol = None

    def _count_sigma(self, sig: np.ndarray, sign: int) -> None:
        for j, s in enumerate(sig):
            self._sig_sum[j] = self._sig_sum.get(j, 0.0) + sign * float(s)
            self._sig_count[j] = self._sig_count.get(j, 0) + sign

    def add(self, rows: Sequence[Sequence[float]] | np.ndarray, rhs: Sequence[float] | np.ndarray,
            sigma: float | Sequence[float] | np.ndarray, t: float = math.nan) -> OnlineUpdate:
        """Fold in one observation ``rows @ p = rhs`` (m rows) with standard errors ``sigma``
        (m values or one) at time ``t``, unless the gate rejects it."""
        A, b, sig = self._check(rows, rhs, sigma)
        aug_u = np.hstack([A, b[:, None]])
        aug_w = aug_u / sig[:, None]
        if self._held is not None:
            held = _Held(float(t), self._k, aug_w, aug_u, sig)
            self._held.append(held)
            self._fold(aug_w, aug_u, sig)
            self.n_accepted += 1
            popped = self._screen()
            verdict = ("outlier" if any(h is held for h in popped)
                       else "held" if self._held is not None else "accepted")
            return self._report(t, verdict, rejected_t=[h.t for h in popped])
        chi2 = threshold = math.nan
        if self.gate_sigmas is not None and self._solve().p is not None:
            chi2, threshold = self._gate(A, b, sig)
            if chi2 > threshold:
                self.n_rejected += 1
                self.rejected_t.append(float(t))
                return self._report(t, "outlier", chi2, threshold, rejected_t=(float(t),))
        self._fold(aug_w, aug_u, sig)
        self.n_accepted += 1
        return self._report(t, "accepted", chi2, threshold)

    # --- the warm-up screening -------------------------------------------------------------------
    def _rebuild(self) -> None:
        """S and U from the held observations (after one was removed)."""
        assert self._held is not None
        n1 = self.n_params + 1
        ws = [math.sqrt(self.forget ** (self._k - 1 - h.k)) for h in self._held]
        zero = np.zeros((n1, n1))
        self._S = _qr_r(np.vstack([zero, *(w * h.aug_w for w, h in zip(ws, self._held))]), n1)
        self._U = _qr_r(np.vstack([zero, *(w * h.aug_u for w, h in zip(ws, self._held))]), n1)
        self._ncoord = float(sum(w * w * len(h.sigma) for w, h in zip(ws, self._held)))
        self._sol = None

    def _deleted_chi2(self) -> np.ndarray | None:
        """Each held observation's χ² against all the others (NaN: not testable), or None
        while the information is rank deficient."""
        assert self._held is not None
        sol = self._solve()
        if sol.p is None or sol.cov is None:
            return None
        out = np.full(len(self._held), np.nan)
        for i, h in enumerate(self._held):
            w = math.sqrt(self.forget ** (self._k - 1 - h.k))
            aw = w * h.aug_w[:, :-1]
            e = w * h.aug_w[:, -1] - aw @ sol.p
            resid_cov = np.eye(len(e)) - aw @ sol.cov @ aw.T     # I - H_ii
            if np.linalg.eigvalsh(resid_cov).min() > _LEVERAGE_TOL:
                out[i] = float(e @ np.linalg.solve(resid_cov, e))
        return out

    def _screen(self) -> list[_Held]:
        """Screen the held observations once there are ``warmup`` of them; returns those
        rejected. Ends the warm-up when every held observation passed."""
        assert self._held is not None and self.gate_sigmas is not None
        rejected: list[_Held] = []
        while self._held is not None and len(self._held) >= self.warmup:
            chi2 = self._deleted_chi2()
            if chi2 is None:
                break
            df = np.array([len(h.sigma) for h in self._held])
            thr = np.array([chi2_threshold(self.gate_sigmas, int(d)) for d in df])
            ratio = np.where(np.isnan(chi2), -np.inf, chi2 / thr)
            worst = int(np.argmax(ratio))
            if ratio[worst] > 1.0:
                h = self._held.pop(worst)
                self._count_sigma(h.sigma, -1)
                self.n_accepted -= 1
                self.n_rejected += 1
                self.rejected_t.append(h.t)
                rejected.append(h)
                self._rebuild()
                continue
            untested = int(np.sum(np.isnan(chi2)))
            if untested == 0:
                self._held = None                    # all passed: the gate takes over
            break
        if self._held is not None and len(self._held) >= WARMUP_LIMIT:
            chi2 = self._deleted_chi2()
            self.n_unscreened += len(self._held) if chi2 is None else int(np.sum(np.isnan(chi2)))
            self._held = None
        return rejected

    # --- design and decisions --------------------------------------------------------------------
    def gains(self, candidate_rows: np.ndarray, sigma: float | Sequence[float] | np.ndarray = 1.0) -> np.ndarray:
        """D-optimal gain of each candidate (M, m, n): ``log det(I + W Y P Yᵀ W)``, the increase of
        ``log det`` of the information its rows (divided by ``sigma``) would bring. A tiny ridge
        keeps ``P`` finite while the information is rank deficient (then the gains rank the
        directions still missing first)."""
        Y = np.asarray(candidate_rows, dtype=float)
        if Y.ndim != 3 or Y.shape[2] != self.n_params or len(Y) == 0:
            raise ArmtwinError(f"candidate rows must be a non-empty (M, m, {self.n_params}) array; got {Y.shape}")
        W = Y / np.broadcast_to(np.asarray(sigma, dtype=float), Y.shape[:2])[..., None]
        info = self.information
        scale = float(np.mean(np.einsum("mij,mij->m", W, W))) / self.n_params
        ridge = 1e-8 * max(scale, float(np.trace(info)) / self.n_params, 1e-300)
        P = np.linalg.inv(info + ridge * np.eye(self.n_params))
        G = np.eye(Y.shape[1])[None] + np.einsum("mij,jk,mlk->mil", W, P, W)
        sign, logdet = np.linalg.slogdet(G)
        return np.where(sign > 0, logdet, -np.inf)

    def moved(self, reference: Sequence[float] | np.ndarray, effect_rows: np.ndarray, *, sigmas: float = 3.0,
              tcp_m: float = 0.001) -> MoveVerdict:
        """Has the estimate moved from ``reference`` by more than ``sigmas`` (Mahalanobis,
        equivalent normal sigmas) and by more than ``tcp_m`` of effect ``‖rows (p - reference)‖``
        for some (m, n) block of ``effect_rows`` (K, m, n), with the information well conditioned
        and the warm-up's observations screened?"""
        ref = _finite(np.asarray(reference, dtype=float).reshape(-1), "reference parameters")
        E = np.asarray(effect_rows, dtype=float)
        if ref.shape != (self.n_params,) or E.ndim != 3 or E.shape[2] != self.n_params or len(E) == 0:
            raise ArmtwinError(f"moved() needs {self.n_params} reference values and (K, m, {self.n_params}) "
                               f"effect rows; got {ref.shape} and {E.shape}")
        sol = self._solve()
        ident = self.identifiable
        if sol.p is None:
            return MoveVerdict(False, math.nan, math.nan, sol.cond, False,
                               f"no estimate yet (information rank {sol.rank} of {self.n_params})")
        d = sol.p - ref
        k = equivalent_sigmas(float(np.sum((sol.R @ d) ** 2)), self.n_params)
        effect = float(np.max(np.linalg.norm(E @ d, axis=-1)))
        screening = self._held is not None
        if screening:
            why = f"still screening the first observations ({len(self._held or [])} held, not yet tested)"
        elif not ident:
            why = f"poorly conditioned (condition number {sol.cond:.3g} >= {self.cond_limit:g})"
        elif k <= sigmas:
            why = f"moved {k:.2f} sigmas <= {sigmas:g}"
        elif effect <= tcp_m:
            why = f"TCP effect {effect * 1000:.3f} mm <= {tcp_m * 1000:.3f} mm"
        else:
            why = f"moved {k:.2f} sigmas and {effect * 1000:.3f} mm of TCP"
        return MoveVerdict(not screening and ident and k > sigmas and effect > tcp_m, k, effect, sol.cond, ident, why)
