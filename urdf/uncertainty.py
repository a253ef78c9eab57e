"""How well a parameter set's lengths are known: their covariance (the ``[uncertainty]`` table
of a parameter set, written by identification), its parsing and its plausibility checks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping

import numpy as np

from armtwin.errors import ArmtwinError
from .toml_fields import need_keys, need_table, read_float, read_vec, toml_list, toml_num

if TYPE_CHECKING:
    from .params import ParameterSet

#: a length known only to worse than this (one standard error, m) is a typo or a unit mix-up
MAX_STD_M = 0.05
#: a positive length's standard error at most this fraction of it (a draw then stays positive)
MAX_STD_FRACTION = 0.25
#: relative tolerance of the symmetry, positive-semi-definiteness and std <-> diagonal checks
_COV_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class LengthUncertainty:
    """How well the lengths are known: their covariance (m^2), rows and columns in ``names``
    (the family's ``param_names``) order, as identification estimates it. ``std`` gives the
    standard errors (m); a length with std 0 is known exactly."""

    names: tuple[str, ...]
    covariance: np.ndarray

    @classmethod
    def exact(cls, names) -> "LengthUncertainty":
        return cls(tuple(names), np.zeros((len(names), len(names))))

    @classmethod
    def from_std(cls, names, std: Mapping[str, float]) -> "LengthUncertainty":
        """Uncorrelated lengths with standard errors ``std`` (m; lengths left out: exact)."""
        return cls(tuple(names), np.diag([float(std.get(k, 0.0)) ** 2 for k in names]))

    @property
    def std(self) -> dict[str, float]:
        return {k: math.sqrt(max(float(v), 0.0)) for k, v in zip(self.names, np.diag(self.covariance))}

    def with_std(self, name: str, value: float) -> "LengthUncertainty":
        """``name``'s standard error set to ``value`` (m), its correlations with the others kept
        (its row and column scaled; from an exact length: uncorrelated)."""
        if not value >= 0:
            raise ArmtwinError(f"uncertainty.std.{name} must be >= 0 m; got {value:g}")
        i, old = self.names.index(name), self.std[name]
        cov = np.array(self.covariance, dtype=float)
        # row and column i scaled by value / old, as (cov / old) * value: |cov[i, j]| <= old * std_j,
        # so no intermediate overflows however small old is
        row = cov[i] / old * value if old > 0 else np.zeros(len(self.names))
        cov[i, :], cov[:, i] = row, row
        cov[i, i] = value * value
        return LengthUncertainty(self.names, cov)

    def toml_lines(self) -> list[str]:
        std = ", ".join(f"{k} = {toml_num(v)}" for k, v in self.std.items())
        rows = [f"    {toml_list(row)}," for row in self.covariance]
        return [f"[uncertainty]  # standard errors (m); covariance (m^2), rows and columns {', '.join(self.names)}",
                f"std = {{{std}}}", "covariance = [", *rows, "]"]


def parse_uncertainty(table, family, where: str) -> LengthUncertainty:
    where = f"{where}: [uncertainty]"
    need_table(table, where)
    need_keys(table, {"std", "covariance"}, set(), where)
    if not table:
        raise ArmtwinError(f"{where} is empty; expected std (a table of lengths) or covariance (a matrix)")
    names = tuple(family.param_names)
    std = table.get("std", {})
    need_table(std, f"{where} std")
    need_keys(std, set(names), set(), f"{where} std of a {family.name} robot")
    std = {k: read_float(v, f"{where} std.{k}") for k, v in std.items()}
    for k, v in std.items():
        if v < 0:
            raise ArmtwinError(f"{where} std.{k} must be >= 0 m; got {v:g}")
    if "covariance" not in table:
        return LengthUncertainty.from_std(names, std)
    rows = table["covariance"]
    if not isinstance(rows, list) or len(rows) != len(names):
        raise ArmtwinError(f"{where} covariance must be {len(names)} rows of {len(names)} numbers "
                           f"({', '.join(names)}); got {rows!r}")
    cov = np.array([read_vec(r, len(names), f"{where} covariance row {i + 1}") for i, r in enumerate(rows)])
    unc = LengthUncertainty(names, cov)
    for k, v in std.items():
        want = unc.std[k]
        if not abs(v - want) <= _COV_RTOL * max(abs(v), want) + 1e-15:
            raise ArmtwinError(f"{where} std.{k} = {v:g} m disagrees with the covariance (its diagonal gives "
                               f"{want:g} m); expected them equal, or only one of std and covariance")
    return unc


def check_uncertainty(ps: "ParameterSet", src: str) -> None:
    """Symmetric, positive semi-definite, finite, plausible standard errors."""
    unc, names = ps.uncertainty, tuple(ps.family.param_names)
    assert unc is not None
    cov = np.asarray(unc.covariance, dtype=float)
    where = f"{src}: uncertainty"
    if tuple(unc.names) != names or cov.shape != (len(names), len(names)):
        raise ArmtwinError(f"{where}: the covariance must be {len(names)} x {len(names)} over {', '.join(names)}; "
                           f"got {cov.shape} over {', '.join(unc.names)}")
    if not np.all(np.isfinite(cov)):
        raise ArmtwinError(f"{where}: the covariance must be finite numbers; got {cov.tolist()}")
    scale = float(np.abs(cov).max())
    if np.abs(cov - cov.T).max() > _COV_RTOL * scale:
        raise ArmtwinError(f"{where}: the covariance must be symmetric; got {cov.tolist()}")
    low = float(np.linalg.eigvalsh(cov).min()) if scale > 0 else 0.0
    if low < -_COV_RTOL * scale:
        raise ArmtwinError(f"{where}: the covariance must be positive semi-definite; it has the eigenvalue "
                           f"{low:.3g} m^2 (a correlation beyond +-1)")
    for k, sd in unc.std.items():
        top = MAX_STD_M if k in ps.family.signed_params else min(MAX_STD_M, MAX_STD_FRACTION * ps.lengths[k])
        if np.diag(cov)[names.index(k)] < 0 or sd > top:
            raise ArmtwinError(f"{where}: std.{k} = {sd:g} m is implausible for {k} = {ps.lengths[k]:g} m; expected "
                               f"0 .. {top:g} m (at most {MAX_STD_M:g} m"
                               + ("" if k in ps.family.signed_params else f" and {MAX_STD_FRACTION:.0%} of the length")
                               + ")")
