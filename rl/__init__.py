"""Discrete planning: joint grids, transition tables filled by the twin, planners, Gymnasium
environments and the pick-and-place task.

Only :mod:`armtwin.rl.table` (``build_table``) and the environments/pick-and-place (which build
tables through a Twin) touch PyBullet; everything else works on plain arrays. Heavy names are
imported lazily.
"""

from .grid import N_ACTIONS, Grid, action_of
from .planners import (FAILURE, NEUTRAL, PLANNERS, SUCCESS, PlanResult, evaluate_policy, plan,
                       policy_iteration, rollout, shortest_path, value_iteration)
from .paths import entry_state, plan_path
from .transitions import Table, goal_states, outcomes

_LAZY = {
    "build_table": ("table", "build_table"),
    "default_cache_dir": ("table", "default_cache_dir"),
    "save_policy": ("policy_io", "save_policy"),
    "load_policy": ("policy_io", "load_policy"),
    "PolicyFile": ("policy_io", "PolicyFile"),
    "ReachEnv": ("envs", "ReachEnv"),
    "PickPlaceEnv": ("envs", "PickPlaceEnv"),
    "pick_and_place": ("pickplace", "pick_and_place"),
}

__all__ = ["FAILURE", "Grid", "NEUTRAL", "N_ACTIONS", "PLANNERS", "PlanResult", "SUCCESS", "Table",
           "action_of", "entry_state", "evaluate_policy", "plan_path", "goal_states", "outcomes", "plan", "policy_iteration",
           "rollout", "shortest_path", "value_iteration", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(f"{__name__}.{mod}"), attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
