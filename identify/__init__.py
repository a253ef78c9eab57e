"""Kinematic identification, pose suggestion, URDF rewriting and the explanation.

Public API::

    read_measurements(path, family, *, limits=None) -> Measurements
    identify(family, q, tcp, *, zero_x=None, sigma=None, method="lstsq", nominal=None)
        -> Identification
    suggest_poses(family, p_nominal, candidates_q, k, *, given_q=None) -> indices
    rewrite_urdf(urdf_text_or_path, family, lengths, out_path, *, force=False, geometry=None, name=None) -> changes
    explain(ps, samples_q, samples_tcp, *, zero_x=None) -> ExplainResult
    OnlineEstimator(model, *, zero_x=None, prior=None, prior_std=None, forget=1.0, gate_sigmas=5.0)
        .add(q, tcp, sigma, t) -> OnlineUpdate; .next_pose(candidates_q); .moved(reference, configurations_q)
    RecursiveLeastSquares(names, ...).add(rows, rhs, sigma, t) -> OnlineUpdate

Any serial chain (a RobotModel from a URDF or a family), over named model quantities::

    analyse_identifiability(model, names=None) -> Identifiability
    identify_chain(model, q, tcp, *, parameters=None, method="nonlinear", sigma=None) -> ChainIdentification
    suggest_chain_poses(model, candidates_q, k, *, parameters=None, given_q=None) -> indices
    rewrite_chain_urdf(urdf_path, values, out_path, *, force=False) -> changes

``import armtwin.identify`` stays light: the names that need sympy (the regressors) or scipy
(the fits, the online estimator) load on first use, yourdfpy only when a URDF is rewritten
(``benchmarks/bench_import.py`` prints the cost; ``tests/test_layout.py`` checks it).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from armtwin.lazy import lazy_names

from .chain_rewrite import chain_urdf_text, rewrite_chain_urdf
from .measurements import Measurements, read_measurements
from .rewrite import rewrite_urdf, urdf_with_lengths, write_params

if TYPE_CHECKING:   # sympy, scipy: imported on first use, see __getattr__
    from .chain import (CHAIN_METHODS, ChainIdentification, Identifiability, analyse_identifiability,
                        chain_regressor, identify_chain)
    from .explanation import ExplainResult, explain
    from .methods import CONDITION_LIMIT, METHODS, Identification, identify
    from .online import AffineModel, OnlineEstimator
    from .perpoint import per_point
    from .poses import greedy_d_optimal, lattice, suggest_chain_poses, suggest_poses
    from .regressor import Regressor, regressor_for
    from .rls import MoveVerdict, NextPose, OnlineUpdate, RecursiveLeastSquares, chi2_threshold, equivalent_sigmas

_HEAVY = {name: module for module, names in {
    "chain": ("CHAIN_METHODS", "ChainIdentification", "Identifiability", "analyse_identifiability", "chain_regressor",
              "identify_chain"),
    "explanation": ("ExplainResult", "explain"),
    "methods": ("CONDITION_LIMIT", "METHODS", "Identification", "identify"),
    "online": ("AffineModel", "OnlineEstimator"),
    "perpoint": ("per_point",),
    "poses": ("greedy_d_optimal", "lattice", "suggest_chain_poses", "suggest_poses"),
    "regressor": ("Regressor", "regressor_for"),
    "rls": ("MoveVerdict", "NextPose", "OnlineUpdate", "RecursiveLeastSquares", "chi2_threshold", "equivalent_sigmas"),
}.items() for name in names}

__all__ = ["AffineModel", "CHAIN_METHODS", "CONDITION_LIMIT", "ChainIdentification", "ExplainResult",
           "Identifiability", "Identification", "METHODS", "Measurements", "MoveVerdict", "NextPose",
           "OnlineEstimator", "OnlineUpdate", "RecursiveLeastSquares", "Regressor", "analyse_identifiability",
           "chain_regressor", "chain_urdf_text", "chi2_threshold", "equivalent_sigmas", "explain",
           "greedy_d_optimal", "identify", "identify_chain", "lattice", "per_point", "read_measurements",
           "regressor_for", "rewrite_chain_urdf", "rewrite_urdf", "suggest_chain_poses", "suggest_poses",
           "urdf_with_lengths", "write_params"]

__getattr__ = lazy_names(__name__, _HEAVY)
