"""Calibration of any serial chain from TCP positions, over named model quantities.

For a serial chain the TCP position is affine in the joint origins' translations::

    tcp(q) = sum_i R_parent(i)(q) t_i  (+ the prismatic joints' travel)

with ``R_parent(i)`` the rotation of joint i's parent link in the base frame, so the column of
``JOINT.origin.x|y|z`` in the regressor is a column of that rotation, exactly, at every pose. A
joint zero offset (``JOINT.offset``: true value = commanded + offset) enters nonlinearly; its
column is the Jacobian column of that joint (linearised). Parameters are named as
:class:`~armtwin.urdf.RobotModel` names them; the default set is every origin translation
component of the chain plus every joint offset (``model.parameter_names()``).

:func:`analyse_identifiability` stacks the regressor at random configurations inside the limits,
scales every column to unit norm and runs a QR decomposition in the set's order (Khalil and
Gautier's base parameters): a column whose diagonal element of ``R`` vanishes lies in the span of
the columns before it, so that parameter is held at its nominal value, and the report says which
combination it moves the TCP like (``joint2.origin.z`` like ``joint1.origin.z``: only their sum
shows in TCP positions) or that it does not move the TCP at all (a wrist roll's offset with the
TCP on its axis).

:func:`identify_chain` fits the identifiable subset: ``lstsq`` solves the problem linearised at
the nominal model once (exact for origin translations alone), ``nonlinear`` iterates
Levenberg-Marquardt on chunks of poses (:mod:`.chunked_lm`) with the analytic regressor. Both
report standard errors, the condition number and the fitted model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterator, Sequence

import numpy as np
import scipy.linalg

from armtwin.errors import ArmtwinError

from .chunked_lm import linearise, solve

if TYPE_CHECKING:
    from armtwin.urdf import RobotModel

__all__ = ["CHAIN_METHODS", "ChainIdentification", "Identifiability", "analyse_identifiability",
           "chain_regressor", "identify_chain"]

CHAIN_METHODS = ("lstsq", "nonlinear")
#: a column whose share outside the span of the columns before it is below this (of its norm) is held
IDENTIFIABLE_RTOL = 1e-7
#: the stacked, weighted regressor of the data must be better conditioned than this
CHAIN_CONDITION_LIMIT = 1e5
#: poses per chunk of the fit (memory about 3 * 8 * parameters bytes per pose)
CHUNK = 20_000


def _indices(model: "RobotModel", names: Sequence[str]) -> list[tuple[str, int, int]]:
    """Per name: ("origin", parent link index in link_names, component) or ("offset", joint index, -1)."""
    out = []
    for n in names:
        model.parameter(n)                                  # raises naming what is expected
        if n.endswith(".offset"):
            out.append(("offset", model.joint_names.index(n[: -len(".offset")]), -1))
        else:
            joint = model.joint(n[:-9])
            out.append(("origin", model.link_names.index(joint.parent), "xyz".index(n[-1])))
    return out


def chain_regressor(model: "RobotModel", Q: object, names: Sequence[str]) -> np.ndarray:
    """d tcp / d parameter (N, 3, P) for joint states ``Q`` (N, nq) and named quantities ``names``
    (exact for origin translations; the Jacobian column for an offset)."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    idx = _indices(model, names)
    frames = model.frames(Q) if any(k == "origin" for k, _, _ in idx) else None
    jac = model.jacobian(Q) if any(k == "offset" for k, _, _ in idx) else None
    out = np.empty(Q.shape[:-1] + (3, len(names)))
    for c, (kind, i, a) in enumerate(idx):
        if kind == "origin":
            assert frames is not None
            out[..., :, c] = frames[..., i, :3, a]
        else:
            assert jac is not None
            out[..., :, c] = jac[..., :, i]
    return out


def _random_q(model: "RobotModel", n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(model.lower, model.upper, size=(n, model.nq))


@dataclass(frozen=True)
class Identifiability:
    """What TCP positions can tell apart (see the module docstring).

    ``identifiable``: the subset that is fitted (in the order of ``candidates``); ``held``: the
    others, kept at the nominal values; ``relations[h]``: for a held ``h``, coefficients ``c`` over
    identifiable names with ``column(h) = sum c[k] column(k)`` (empty: ``h`` does not move the TCP);
    ``condition_number``: of the identifiable columns (unit-norm) at the sampled configurations."""

    candidates: tuple[str, ...]
    identifiable: tuple[str, ...]
    held: tuple[str, ...]
    relations: dict[str, dict[str, float]]
    condition_number: float
    n_configurations: int

    def lines(self) -> list[str]:
        """One line per held parameter: why it is held."""
        out = []
        for h in self.held:
            rel = self.relations.get(h, {})
            if not rel:
                out.append(f"{h}: held, it does not move the TCP position")
                continue
            terms = "".join(f"{' + ' if c >= 0 else ' - '}{abs(c):.6g} {k}" for k, c in rel.items())
            terms = terms[3:] if terms.startswith(" + ") else "-" + terms[3:]
            order = " (to first order)" if h.endswith(".offset") or any(k.endswith(".offset") for k in rel) else ""
            out.append(f"{h}: held, it moves the TCP like {terms}{order}: only the combination is identifiable "
                       f"from TCP positions")
        return out

    def to_json(self) -> dict[str, object]:
        return {"identifiable": list(self.identifiable), "held": list(self.held),
                "relations": {k: dict(v) for k, v in self.relations.items()},
                "condition_number": float(self.condition_number), "n_configurations": int(self.n_configurations)}


def analyse_identifiability(model: "RobotModel", names: Sequence[str] | None = None, *, Q: object = None,
                            n_configurations: int | None = None, seed: int = 0) -> Identifiability:
    """Which of ``names`` (default ``model.parameter_names()``) TCP positions determine, from the
    regressor at ``Q`` or at ``n_configurations`` random configurations inside the limits
    (default ``max(64, 2 * len(names))``)."""
    cand = tuple(model.parameter_names() if names is None else names)
    if len(set(cand)) != len(cand):
        dup = sorted({n for n in cand if cand.count(n) > 1})
        raise ArmtwinError(f"parameters named twice: {', '.join(dup)}; expected each once")
    if not cand:
        raise ArmtwinError("no parameters to identify; expected at least one model quantity")
    if Q is None:
        count = n_configurations or max(64, 2 * len(cand))
        Qa = _random_q(model, count, seed)
    else:
        Qa = np.atleast_2d(np.asarray(Q, dtype=float))
    A = chain_regressor(model, Qa, cand).reshape(-1, len(cand))
    norms = np.linalg.norm(A, axis=0)
    top = float(norms.max()) if norms.size else 0.0
    effect = norms > 1e-12 * max(top, 1e-300)
    An = np.where(effect, A / np.where(effect, norms, 1.0), 0.0)
    R = np.asarray(np.linalg.qr(An, mode="r")) if An.shape[0] else np.zeros((0, len(cand)))
    diag = np.zeros(len(cand))
    diag[:min(R.shape)] = np.abs(np.diag(R))
    keep = [i for i in range(len(cand)) if effect[i] and diag[i] > IDENTIFIABLE_RTOL]
    held = [i for i in range(len(cand)) if i not in keep]
    relations: dict[str, dict[str, float]] = {}
    basis = A[:, keep]
    for h in held:
        if not effect[h] or not keep:
            relations[cand[h]] = {}
            continue
        c = np.linalg.lstsq(basis, A[:, h], rcond=None)[0]
        relations[cand[h]] = {cand[keep[i]]: float(v) for i, v in enumerate(c) if abs(v) > 1e-9}
    s = np.linalg.svd(An[:, keep], compute_uv=False) if keep else np.array([1.0])
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    return Identifiability(cand, tuple(cand[i] for i in keep), tuple(cand[i] for i in held), relations, cond, len(Qa))


@dataclass
class ChainIdentification:
    """Result of :func:`identify_chain`: ``parameters``/``std`` (m, or rad / m for an offset) of
    the identified quantities, their ``nominal`` values, ``covariance`` (in ``parameters`` order),
    the ``condition_number`` of the stacked weighted regressor at the answer, ``residuals`` (N, 3)
    measured minus fitted (m), the ``identifiability`` report and the fitted ``model``."""

    method: str
    n_points: int
    parameters: dict[str, float]
    nominal: dict[str, float]
    std: dict[str, float]
    covariance: np.ndarray | None
    condition_number: float
    residual_rms_m: float
    residuals: np.ndarray
    identifiability: Identifiability
    model: "RobotModel"
    held: dict[str, float] = field(default_factory=dict)

    def lines(self) -> list[str]:
        """A report: every identified quantity nominal -> fitted (+- std), then the held ones."""
        out = [f"{self.method}: {len(self.parameters)} parameters from {self.n_points} poses, residual RMS "
               f"{self.residual_rms_m * 1000:.4f} mm, condition number {self.condition_number:.3g}"]
        for k, v in self.parameters.items():
            scale, unit = (1000.0, "mm") if not k.endswith(".offset") or self._prismatic(k) else (1.0, "rad")
            sd = self.std.get(k)
            out.append(f"  {k}: {self.nominal[k] * scale:.6g} -> {v * scale:.6g} {unit}"
                       + ("" if sd is None else f" (+- {sd * scale:.3g})"))
        out += [f"  {line}" for line in self.identifiability.lines()]
        return out

    def _prismatic(self, name: str) -> bool:
        return self.model.joint(name[: -len(".offset")]).type == "prismatic"

    def to_json(self) -> dict[str, object]:
        return {"method": self.method, "n_points": int(self.n_points),
                "parameters": {k: float(v) for k, v in self.parameters.items()},
                "nominal": {k: float(v) for k, v in self.nominal.items()},
                "std": {k: float(v) for k, v in self.std.items()},
                "held": {k: float(v) for k, v in self.held.items()},
                "residual_rms_m": float(self.residual_rms_m), "condition_number": float(self.condition_number),
                "identifiability": self.identifiability.to_json()}


def _inputs(model: "RobotModel", Q: object, tcp: object, sigma: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Qa = np.atleast_2d(np.asarray(Q, dtype=float))
    Pa = np.atleast_2d(np.asarray(tcp, dtype=float))
    if Qa.ndim != 2 or Qa.shape[1] != model.nq or Pa.shape != (len(Qa), 3):
        raise ArmtwinError(f"joint states must be (N, {model.nq}) ({', '.join(model.joint_names)}) and TCP positions "
                           f"(N, 3); got {Qa.shape} and {Pa.shape}")
    if not (np.all(np.isfinite(Qa)) and np.all(np.isfinite(Pa))):
        raise ArmtwinError("joint states and TCP positions must be finite numbers")
    if sigma is None:
        w = np.ones_like(Pa)
    else:
        s = np.broadcast_to(np.asarray(sigma, dtype=float), Pa.shape)
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ArmtwinError("standard deviations sigma must be finite and > 0 (m)")
        w = 1.0 / s
    return Qa, Pa, w


def identify_chain(model: "RobotModel", Q: object, tcp: object, *, parameters: Sequence[str] | None = None,
                   method: str = "nonlinear", sigma: object = None,
                   identifiability: Identifiability | None = None,
                   cond_limit: float = CHAIN_CONDITION_LIMIT) -> ChainIdentification:
    """Fit named quantities of ``model`` to TCP positions ``tcp`` (N, 3, base frame, m) measured at
    joint states ``Q`` (N, nq). ``parameters``: the candidates (default: every origin translation
    of the chain and every joint offset; ``lstsq`` without offsets by default), reduced to the
    identifiable subset (``identifiability``, or :func:`analyse_identifiability`); ``sigma``:
    per-axis standard deviations (scalar or (N, 3), m) weight the fit and give the standard errors
    (otherwise the residuals do). ArmtwinError when the poses cannot determine the subset."""
    if method not in CHAIN_METHODS:
        raise ArmtwinError(f"unknown identification method {method!r}; expected one of {', '.join(CHAIN_METHODS)}")
    Qa, Pa, w = _inputs(model, Q, tcp, sigma)
    if parameters is None:
        parameters = model.parameter_names(offsets=method == "nonlinear")
    ident = identifiability or analyse_identifiability(model, parameters)
    names = ident.identifiable
    if not names:
        raise ArmtwinError("none of the parameters moves the TCP position; nothing to identify")
    n = len(Qa)
    x0 = np.array([model.parameter(k) for k in names])

    def chunks(x: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        m = model.with_parameters(dict(zip(names, x)))
        for i in range(0, n, CHUNK):
            part = slice(i, i + CHUNK)
            ww = w[part]
            yield ((m.tcp(Qa[part]) - Pa[part]) * ww).ravel(), \
                (chain_regressor(m, Qa[part], names) * ww[:, :, None]).reshape(-1, len(names))

    start = linearise(chunks, x0)
    _check_rank(names, start.R, n, cond_limit)
    if method == "lstsq":
        step = -scipy.linalg.solve_triangular(start.R, start.qtr)
        sol = linearise(chunks, x0 + step)
    else:
        sol = solve(chunks, x0)
    cond = _check_rank(names, sol.R, n, cond_limit)
    fitted = model.with_parameters(dict(zip(names, sol.x)))
    resid = Pa - fitted.tcp(Qa)
    dof = sol.rows - len(names)
    r_inv = scipy.linalg.solve_triangular(sol.R, np.eye(len(names)))
    unit: np.ndarray = r_inv @ r_inv.T
    cov: np.ndarray | None = unit
    if sigma is None:
        cov = unit * (sol.cost / dof) if dof > 0 else None
    std = {} if cov is None else {k: float(math.sqrt(max(v, 0.0))) for k, v in zip(names, np.diag(cov))}
    return ChainIdentification(
        method=method, n_points=n, parameters={k: float(v) for k, v in zip(names, sol.x)},
        nominal={k: float(v) for k, v in zip(names, x0)}, std=std,
        covariance=None if cov is None else 0.5 * (cov + cov.T), condition_number=cond,
        residual_rms_m=float(np.sqrt(np.mean(resid ** 2))), residuals=resid, identifiability=ident, model=fitted,
        held={k: model.parameter(k) for k in ident.held})


def _check_rank(names: Sequence[str], R: np.ndarray, n_poses: int, cond_limit: float) -> float:
    """The condition number of the stacked regressor (``R`` has its singular values), or ArmtwinError."""
    s = np.linalg.svd(R, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if cond < cond_limit:
        return cond
    _, _, vt = np.linalg.svd(R)
    weak = [str(names[int(i)]) for i in np.flatnonzero(np.abs(vt[-1]) > 0.1)] or [str(n) for n in names]
    why = "rank deficient" if s[-1] <= 1e-12 * s[0] else f"condition number {cond:.3g} > {cond_limit:g}"
    raise ArmtwinError(f"cannot identify {len(names)} parameters from {n_poses} pose(s) ({why}): "
                       f"{', '.join(weak)} not determined; expected more distinct poses (at least "
                       f"{math.ceil(len(names) / 3)}, better several times that) spread over the joint ranges "
                       f"(suggest_chain_poses picks good ones)")
