"""Discrete planning: joint grids, transition tables filled by the twin, planners, Gymnasium
environments and the pick-and-place task.

The planners, grids, tables, paths and policy files work on plain arrays. The table builder
(:mod:`armtwin.rl.table`), the environments and pick-and-place build tables through a PyBullet
twin; their names load on first use so that ``import armtwin.rl`` does not start PyBullet.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from armtwin.lazy import lazy_names

from .grid import Grid, action_of
from .paths import entry_state, plan_path
from .planners import (
    FAILURE,
    NEUTRAL,
    PLANNERS,
    SUCCESS,
    PlanResult,
    evaluate_policy,
    plan,
    policy_iteration,
    rollout,
    shortest_path,
    value_iteration,
)
from .policy_io import PolicyFile, load_policy, save_policy
from .transitions import Table, goal_states, outcomes

if TYPE_CHECKING:   # heavy (PyBullet, gymnasium): imported on first use, see __getattr__
    from .cache import default_cache_dir
    from .envs import PickPlaceEnv, ReachEnv
    from .pickplace import pick_and_place
    from .table import build_table

_HEAVY = {"build_table": "table", "default_cache_dir": "cache", "ReachEnv": "envs",
          "PickPlaceEnv": "envs", "pick_and_place": "pickplace"}

__all__ = ["FAILURE", "Grid", "NEUTRAL", "PLANNERS", "PickPlaceEnv", "PlanResult", "PolicyFile",
           "ReachEnv", "SUCCESS", "Table", "action_of", "build_table", "default_cache_dir", "entry_state",
           "evaluate_policy", "goal_states", "load_policy", "outcomes", "pick_and_place", "plan", "plan_path",
           "policy_iteration", "rollout", "save_policy", "shortest_path", "value_iteration"]

__getattr__ = lazy_names(__name__, _HEAVY)
