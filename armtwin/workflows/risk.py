"""How many states of a plan's paths are uncertain: they (or the move on along the path) collide
in some, but not all, twins drawn from the lengths' uncertainty. ``armtwin demo`` counts them
on the executed paths before and after identification, ``armtwin explain`` on the policy's
paths under the trained set and under the lengths identified from the samples (or the real arm's
measurements).
"""

from __future__ import annotations

import numpy as np

from armtwin.errors import ArmtwinError

__all__ = ["SAMPLES", "explain_paths_uncertainty", "explain_uncertainty", "plan_risk", "uncertain_path_states"]

#: twins drawn from the uncertainty to label the paths' states
SAMPLES = 16


def uncertain_path_states(ps, scene, paths, *, samples: int = SAMPLES, seed: int = 0) -> dict:
    """For joint ``paths`` (a list of (N, nq) arrays): ``states`` (how many), ``uncertain`` (how many
    collide, or move on into a collision, in some but not all of ``samples`` twins drawn from
    ``ps.uncertainty``; none without one), ``certain`` (in all of them), ``worst`` (the largest
    probability), ``samples`` and ``std_m`` (the standard errors, m)."""
    from armtwin.rl.uncertainty import path_probabilities, uncertain_count

    paths = [np.asarray(p, dtype=float).reshape(-1, ps.nq) for p in paths]
    paths = [p[ps.within_limits(p)] for p in paths if len(p)]
    paths = [p for p in paths if len(p)]
    std = {} if ps.uncertainty is None else dict(ps.uncertainty.std)
    out = {"states": int(sum(len(p) for p in paths)), "uncertain": 0, "certain": 0, "worst": 0.0,
           "samples": int(samples), "std_m": std}
    if ps.uncertainty is not None and paths:
        prob = np.concatenate([path_probabilities(ps, scene, p, samples, seed=seed) for p in paths])
        out.update(uncertain=uncertain_count(prob), certain=int(np.count_nonzero(prob >= 1)),
                   worst=float(prob.max()))
    return out


def explain_uncertainty(pf, samples_q, samples_tcp, *, zero_x=None, seed: int = 0, samples: int = SAMPLES) -> dict:
    """The policy's paths (from several start states, seeded) counted under the trained set's
    ``[uncertainty]`` ("before") and under the lengths and covariance a least-squares fit of
    ``samples_q`` / ``samples_tcp`` identifies ("after"; ``None`` when they cannot be fitted)."""
    from .rollout import policy_paths

    paths = [pf.grid.q(p) for p in policy_paths(pf, seed=seed)]
    return explain_paths_uncertainty(pf.ps, pf.scene(), paths, samples_q, samples_tcp, zero_x=zero_x, seed=seed,
                                     samples=samples)


def explain_paths_uncertainty(ps, scene, paths, samples_q, samples_tcp, *, zero_x=None, seed: int = 0,
                              samples: int = SAMPLES) -> dict:
    """:func:`explain_uncertainty` of joint ``paths`` (a list of (N, 3) arrays; a path file's)."""
    from armtwin.identify import identify
    from armtwin.identify.rewrite import identified_params

    before = uncertain_path_states(ps, scene, paths, samples=samples, seed=seed)
    after = None
    try:
        fit = identify(ps.family, samples_q, samples_tcp, zero_x=zero_x, method="lstsq", nominal=ps.lengths)
        fitted = identified_params(ps, fit.parameters, covariance=fit.covariance)
    except ArmtwinError:
        fitted = None
    if fitted is not None:
        after = uncertain_path_states(fitted, scene, paths, samples=samples, seed=seed)
        after["lengths"] = dict(fitted.lengths)
    return {"before": before, "after": after}


def plan_risk(pol):
    """(S,) per state of a policy file: the larger of its collision probability and its planned
    move's, and 1 where the nominal table says the state or that move collides (what the view
    colours; None for a policy trained without sampled twins)."""
    if pol.collision_probability is None:
        return None
    S = pol.grid.n_states
    rows, action = np.arange(S), pol.policy.astype(np.int64)
    risk = np.maximum(pol.collision_probability, pol.motion_collision_probability[rows, action])
    nominal = np.asarray(pol.collides, dtype=bool) | np.asarray(pol.table.failure_mask())[rows, action]
    return np.where(nominal, np.float32(1.0), risk)
