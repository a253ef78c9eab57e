"""The explanation step (the paper's Table 1): derive the robot's lengths from joint states and
TCP positions sampled while the learned policy runs, and compare them with the twin's lengths.

Per sample the paper's per-point method gives one parameter set; the table reports the twin's
lengths, the average absolute deviation of the derived values (m) and that deviation in percent
of the length. A clean implementation deviates at floating-point level (the paper reports
0.16–0.25 % for robot 1); samples measured on the real arm show how far the model that was
learned is from the real robot.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

from .methods import identify

if TYPE_CHECKING:
    from armtwin.urdf import ParameterSet

__all__ = ["ExplainResult", "explain"]


@dataclass
class ExplainResult:
    """Table 1 of the paper for one robot.

    ``lengths``: the twin's lengths (m); ``per_point``: one derived parameter dict per sample;
    ``avg_dev_m`` / ``avg_dev_pct``: mean |derived - twin| per parameter (m, % of |length|);
    ``residuals`` (N, 3): TCP error of each sample's own parameters (m); ``fit``: the lstsq fit
    of all samples together (dict) for reference.
    """

    robot: str
    family: str
    n_samples: int
    zero_x: float
    lengths: dict[str, float]
    per_point: list[dict[str, float]]
    avg_dev_m: dict[str, float]
    avg_dev_pct: dict[str, float]
    fit: dict[str, float] = field(default_factory=dict)
    source: str = "twin"
    skipped: int = 0
    samples_q: np.ndarray | None = None
    samples_tcp: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)

    def per_sample_deviation(self) -> np.ndarray:
        """(N, n_params) derived minus twin lengths (m)."""
        names = list(self.lengths)
        return np.array([[d[k] - self.lengths[k] for k in names] for d in self.per_point])

    def to_json(self) -> dict:
        return {
            "robot": self.robot,
            "family": self.family,
            "source": self.source,
            "n_samples": int(self.n_samples),
            "zero_x": float(self.zero_x),
            "lengths": {k: float(v) for k, v in self.lengths.items()},
            "avg_dev_m": {k: float(v) for k, v in self.avg_dev_m.items()},
            "avg_dev_pct": {k: float(v) for k, v in self.avg_dev_pct.items()},
            "per_point": [{k: float(v) for k, v in d.items()} for d in self.per_point],
            "skipped_singular": int(self.skipped),
            "fit": {k: float(v) for k, v in self.fit.items()},
            "warnings": list(self.warnings),
        }

    def table(self) -> str:
        """The paper's Table 1 layout as text."""
        names = list(self.lengths)
        w = 12
        from armtwin.text import shown

        head = f"{shown(self.robot)} ({self.n_samples} samples from the {shown(self.source)})"
        lines = [head, f"{'':<15}" + "".join(f"{k:>{w}}" for k in names)]
        lines.append(f"{'Robot len.[m]':<15}" + "".join(f"{self.lengths[k]:>{w}.6g}" for k in names))
        lines.append(f"{'Avg. dev.[m]':<15}" + "".join(f"{self.avg_dev_m[k]:>{w}.3g}" for k in names))
        lines.append(f"{'Avg. dev.[%]':<15}" + "".join(f"{self.avg_dev_pct[k]:>{w}.3g}" for k in names))
        if self.fit:
            lines.append(f"{'lstsq fit [m]':<15}" + "".join(f"{self.fit[k]:>{w}.6g}" for k in names))
        return "\n".join(lines)


def explain(ps: "ParameterSet", samples_q: ArrayLike, samples_tcp: ArrayLike, *, zero_x: float | None = None,
            source: str = "twin") -> ExplainResult:
    """Derive lengths per sample (per-point method) and compare them with ``ps``'s lengths.

    ``samples_q`` (N, 3) joint states and ``samples_tcp`` (N, 3) TCP positions (m) sampled
    during operation; ``zero_x`` the TCP_x measured at the all-zero pose (default: the
    symbolic model's value for ``ps``, i.e. what the twin reports).
    """
    fam = ps.family
    q = np.atleast_2d(np.asarray(samples_q, dtype=float))
    tcp = np.atleast_2d(np.asarray(samples_tcp, dtype=float))
    if len(q) == 0:
        raise ArmtwinError("explain needs at least one sampled pose; got none")
    if zero_x is None:
        zero_x = float(fam.fk(np.zeros(fam.n_joints), ps.p)[0])
    from .perpoint import SINGULAR_LIMIT, per_point_condition
    keep = per_point_condition(fam, q) < SINGULAR_LIMIT
    if not np.any(keep):
        raise ArmtwinError(f"none of the {len(q)} sampled poses gives a solvable per-point "
                           f"system; expected poses away from the method's singularities")
    skipped = int(np.sum(~keep))
    q, tcp = q[keep], tcp[keep]
    res = identify(fam, q, tcp, zero_x=zero_x, method="per-point", nominal=ps.lengths)
    names = tuple(fam.param_names)
    P = np.array([[d[k] for k in names] for d in res.per_point])
    dev = np.abs(P - ps.p[None, :]).mean(axis=0)
    pct = 100.0 * dev / np.maximum(np.abs(ps.p), 1e-12)
    fit = {}
    try:
        fit = identify(fam, q, tcp, zero_x=zero_x, method="lstsq").parameters
    except ArmtwinError:
        pass
    warnings = _warnings(fam, q, tcp, float(zero_x), skipped)
    return ExplainResult(
        robot=ps.name, family=fam.name, n_samples=len(q), zero_x=float(zero_x),
        lengths={k: float(ps.lengths[k]) for k in names}, per_point=res.per_point,
        avg_dev_m=dict(zip(names, map(float, dev))), avg_dev_pct=dict(zip(names, map(float, pct))),
        fit=fit, source=source, skipped=skipped, samples_q=q, samples_tcp=tcp, warnings=warnings)


#: a pose whose per-point system has a larger condition number amplifies measurement errors
ILL_CONDITIONED = 100.0
#: m: the smallest disagreement between --zero-x and the poses' own estimate that is reported
ZERO_X_FLOOR_M = 0.001


def _warnings(fam, q, tcp, zero_x, skipped) -> list[str]:
    """What makes the table misleading: ill-conditioned per-point systems, and a ``zero_x`` the
    poses themselves contradict (their lstsq fit without it predicts another TCP_x at zero)."""
    from .perpoint import per_point_condition

    out = []
    cond = per_point_condition(fam, q)
    bad = int(np.sum(cond >= ILL_CONDITIONED))
    if bad or skipped:
        out.append(f"{bad + skipped} of {len(q) + skipped} poses have an ill-conditioned per-point system "
                   f"(condition >= {ILL_CONDITIONED:g}{f'; {skipped} singular' if skipped else ''}): their derived "
                   "lengths amplify the measurement errors (the lstsq fit over all poses does not have this problem)")
    try:
        alone = identify(fam, q, tcp, method="lstsq")
    except ArmtwinError:
        return out
    p = alone.p
    zero = np.zeros(fam.n_joints)
    predicted = float(fam.fk(zero, p)[0])
    eps = 1e-6
    grad = np.array([(fam.fk(zero, p + eps * e)[0] - predicted) / eps for e in np.eye(len(p))])
    std = np.array([alone.std.get(k, 0.0) for k in fam.param_names])
    spread = float(np.sqrt(np.sum((grad * std) ** 2)))
    limit = max(ZERO_X_FLOOR_M, 4.0 * spread, 2.0 * alone.residual_rms_m)
    if abs(zero_x - predicted) > limit:
        fitted = ", ".join(f"{k} = {v:.4f}" for k, v in alone.parameters.items())
        out.append(f"--zero-x {zero_x:.4f} m disagrees with the poses: without it they put TCP_x at the all-zero pose "
                   f"at {predicted:.4f} ± {spread:.4f} m ({1000 * (zero_x - predicted):+.1f} mm); the per-point "
                   f"lengths rest on --zero-x, the poses alone fit {fitted} m")
    return out
