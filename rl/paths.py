"""From a continuous joint state into a goal region, on a table (arrays and callables only).

A real arm (or an IK-refined pose) sits between grid states. :func:`entry_state` picks the
grid state to join: the nearest free corner or neighbour of the arm's cell that a straight
joint-space segment reaches without collision (``segment_collides(q_a, q_b) -> bool``, e.g.
built from a twin by :func:`armtwin.rl.pickplace.segment_checker`) and — given ``reachable``,
the states from which the goal can be reached — from which the goal can be reached. Joining a
free neighbour that leads nowhere would strand the arm next to an obstacle.
:func:`plan_path` plans from there into the goal region with any planner and checks that the
path ends in a success; :func:`pose_goal` is the goal region of one exact joint state and
:func:`path_to_pose` the joint path that ends on it.
"""

from __future__ import annotations

import numpy as np

from armtwin.errors import ArmtwinError

from .planners import SUCCESS, plan, rollout
from .transitions import outcomes


def neighbour_states(grid, q) -> np.ndarray:
    """The grid states of the 3 x ... x 3 block (one step either way along every joint) around
    the grid point nearest ``q``, nearest first."""
    q = np.asarray(q, dtype=float)
    n = grid.n_joints
    base = np.rint((q - grid.lower) / grid.step_size).astype(np.int64)
    offsets = np.stack(np.meshgrid(*[np.arange(-1, 2)] * n, indexing="ij"), -1).reshape(-1, n)
    idx = base + offsets
    idx = idx[np.all((idx >= 0) & (idx < grid.bins), axis=1)]
    states = grid.encode(idx)
    dist = np.linalg.norm((grid.q(states) - q) / grid.step_size, axis=1)
    return states[np.argsort(dist, kind="stable")]


def entry_state(table, q, segment_collides=None, reachable=None) -> int:
    """The free grid state to join from joint state ``q`` (see the module docstring);
    ``reachable`` (S,) bool, when given, admits only states from which the goal can be reached."""
    grid = table.grid
    q = np.asarray(q, dtype=float)
    states = neighbour_states(grid, q)
    states = states[~np.asarray(table.collides)[states]]
    where = np.round(q, 4).tolist()
    if len(states) == 0:
        raise ArmtwinError(f"joint state {where} has no free grid state next to it; "
                           "expected a free start (try more bins)")
    if reachable is not None:
        states = states[np.asarray(reachable, dtype=bool)[states]]
        if len(states) == 0:
            raise ArmtwinError(f"the goal cannot be reached from joint state {where}: none of the free grid states "
                               "next to it leads there without a collision in this scene")
    for s in states:
        if segment_collides is None or not segment_collides(q, grid.q(s)):
            return int(s)
    lead = " that leads to the goal" if reachable is not None else ""
    raise ArmtwinError(f"no free grid state{lead} is reachable on a straight line from joint state {where}; "
                       "expected a free start")


def pose_goal(table, q, segment_collides=None) -> np.ndarray:
    """(S,) bool: the free grid states next to joint state ``q`` from which a straight segment
    reaches ``q`` without collision — the goal region for visiting ``q`` exactly."""
    mask = np.zeros(table.n_states, dtype=bool)
    q = np.asarray(q, dtype=float)
    for s in neighbour_states(table.grid, q):
        if table.collides[s] or (segment_collides is not None and segment_collides(table.grid.q(s), q)):
            continue
        mask[s] = True
    if not mask.any():
        raise ArmtwinError(f"joint state {np.round(q, 4).tolist()} cannot be joined from any free grid state next to "
                           "it on a straight line; expected a free pose away from the obstacles (try more bins)")
    return mask


def plan_path(table, goal_mask, start_q, *, planner: str = "shortest", segment_collides=None,
              max_steps: int | None = None) -> np.ndarray:
    """Grid states from the entry state of ``start_q`` into ``goal_mask`` (a single state if the
    entry state is a goal already). Raises ArmtwinError when no collision-free path exists."""
    goal_mask = np.asarray(goal_mask, dtype=bool)
    out = outcomes(table, goal_mask)
    res = plan(planner, table.next_state, out)
    reachable = goal_mask | (res.value > 0)
    where = np.round(np.asarray(start_q, dtype=float), 4).tolist()
    near = neighbour_states(table.grid, start_q)
    near = near[~np.asarray(table.collides)[near]]
    if len(near) and not reachable[near].any():
        raise ArmtwinError(f"the target cannot be reached from {where} without a collision in this scene "
                           "(no free grid state next to the start leads to it)")
    s0 = entry_state(table, start_q, segment_collides, reachable=reachable)
    if goal_mask[s0]:
        return np.array([s0])
    steps = 4 * int(np.sum(table.grid.bins)) if max_steps is None else int(max_steps)
    path = rollout(res.policy, table.next_state, out, s0, steps)
    if len(path) < 2 or out[path[-2], res.policy[path[-2]]] != SUCCESS:
        raise ArmtwinError(f"the target cannot be reached from {where} without a collision in this scene")
    return path


def path_to_pose(table, q_from, q_goal, *, planner: str = "shortest", segment_collides=None,
                 max_steps: int | None = None) -> np.ndarray:
    """Joint path (N, n) from ``q_from`` through the table to exactly ``q_goal`` (``q_from`` its
    first row, ``q_goal`` its last): straight there within one grid step when the segment is
    free, else planned into :func:`pose_goal` of ``q_goal``."""
    q_from, q_goal = np.asarray(q_from, dtype=float), np.asarray(q_goal, dtype=float)
    if np.abs(q_from - q_goal).max() < 1e-12:
        return q_goal[None].copy()
    near = np.all(np.abs(q_from - q_goal) <= table.grid.step_size + 1e-12)
    if near and (segment_collides is None or not segment_collides(q_from, q_goal)):
        return np.vstack([q_from, q_goal])
    path = plan_path(table, pose_goal(table, q_goal, segment_collides), q_from, planner=planner,
                     segment_collides=segment_collides, max_steps=max_steps)
    return np.vstack([q_from, table.grid.q(path), q_goal])
