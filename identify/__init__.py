"""Kinematic identification, pose suggestion, URDF rewriting and the explanation.

Public API::

    read_measurements(path, family, *, limits=None) -> Measurements
    identify(family, q, tcp, *, zero_x=None, sigma=None, method="lstsq", nominal=None)
        -> Identification
    suggest_poses(family, p_nominal, candidates_q, k, *, given_q=None) -> indices
    rewrite_urdf(urdf_text_or_path, family, lengths, out_path, *, force=False, geometry=None, name=None) -> changes
    explain(ps, samples_q, samples_tcp, *, zero_x=None) -> ExplainResult

``import armtwin.identify`` stays light: the names that need sympy (the regressors) or scipy
(the fits) load on first use, yourdfpy only when a URDF is rewritten
(``benchmarks/bench_import.py`` prints the cost; ``tests/test_layout.py`` checks it).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from armtwin.lazy import lazy_names

from .measurements import Measurements, read_measurements
from .rewrite import rewrite_urdf, urdf_with_lengths, write_params

if TYPE_CHECKING:   # sympy, scipy: imported on first use, see __getattr__
    from .explanation import ExplainResult, explain
    from .methods import CONDITION_LIMIT, METHODS, Identification, identify
    from .perpoint import per_point
    from .poses import lattice, suggest_poses
    from .regressor import Regressor, regressor_for

_HEAVY = {"ExplainResult": "explanation", "explain": "explanation", "CONDITION_LIMIT": "methods",
          "METHODS": "methods", "Identification": "methods", "identify": "methods", "per_point": "perpoint",
          "lattice": "poses", "suggest_poses": "poses", "Regressor": "regressor", "regressor_for": "regressor"}

__all__ = ["CONDITION_LIMIT", "ExplainResult", "Identification", "METHODS", "Measurements",
           "Regressor", "explain", "identify", "lattice", "per_point", "read_measurements",
           "regressor_for", "rewrite_urdf", "suggest_poses", "urdf_with_lengths",
           "write_params"]

__getattr__ = lazy_names(__name__, _HEAVY)
