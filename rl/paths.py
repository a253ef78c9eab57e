"""From a continuous joint state into a goal region, on a table (arrays and callables only).

A real arm (or an IK-refined pose) sits between grid states. :func:`entry_state` picks the
grid state to join: among the free grid states within :data:`ENTRY_RADIUS` steps per joint of
the arm (widening to twice and three times that when none will do), nearest first, the first
that a straight joint-space segment reaches without collision (``segment_collides(q_a, q_b) -> bool``; from a twin, :func:`armtwin.rl.pickplace.segment_checker`
proves every segment free, :mod:`armtwin.rl.segment`) and — given ``reachable``, the states from
which the goal can be reached — from which the goal can be reached. Joining a free neighbour
that leads nowhere would strand the arm next to an obstacle; trying only the nearest grid
states would strand it in a pocket it reached on a refined path. When no state can be joined
the error says why: the start itself collides (and with what), no free state is near, none of
them leads to the goal, or every segment to the :data:`ENTRY_TRIES` nearest is blocked (and by
which pairs). Without a segment check, only the 3 x 3 x 3 block around the arm's cell is joined.
:func:`plan_path` plans from there into the goal region with any planner and checks that the
path ends in a success; :func:`pose_goal` is the goal region of one exact joint state and
:func:`path_to_pose` the joint path that ends on it.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from armtwin.errors import ArmtwinError

from .planners import SUCCESS, plan, rollout
from .transitions import outcomes

#: grid steps per joint around a joint state within which the grid states to join are sought
ENTRY_RADIUS = 3
#: how many of the nearest candidates a straight segment is tried to before giving up
ENTRY_TRIES = 12


def neighbour_states(grid, q, radius: int = 1) -> np.ndarray:
    """The grid states within ``radius`` steps per joint of the grid point nearest ``q`` (the
    3 x 3 x 3 block for ``radius`` 1), nearest ``q`` first (distance in grid steps)."""
    q = np.asarray(q, dtype=float)
    base = np.rint((q - grid.lower) / grid.step_size).astype(np.int64)
    span = np.arange(-int(radius), int(radius) + 1)
    offsets = np.stack(np.meshgrid(*[span] * 3, indexing="ij"), -1).reshape(-1, 3)
    idx = base + offsets
    idx = idx[np.all((idx >= 0) & (idx < grid.bins), axis=1)]
    states = grid.encode(idx)
    dist = np.linalg.norm((grid.q(states) - q) / grid.step_size, axis=1)
    return states[np.argsort(dist, kind="stable")]


def _where(q) -> list:
    return np.round(np.asarray(q, dtype=float), 4).tolist()


def _blocked_by(segment_collides, pairs, lead: str = "blocked by") -> str:
    """``" (blocked by link3-post: 8, ...)"``: what blocks the segments ``pairs`` [(q_a, q_b)],
    when the checker can say (``segment_collides.blocking(q_a, q_b) -> (what, q) | None``, as
    :class:`armtwin.rl.segment.SegmentChecker` does)."""
    blocking = getattr(segment_collides, "blocking", None)
    if blocking is None or not pairs:
        return ""
    found = [blocking(a, b) for a, b in pairs]
    seen = Counter(f[0] for f in found if f is not None)
    if not seen:
        return ""
    first = next(f for f in found if f is not None)
    if len(pairs) == 1:
        return f" ({lead} {first[0]} at {_where(first[1])})"
    return (f" ({lead} " + ", ".join(f"{what}: {k}" for what, k in seen.most_common()) +
            f"; the nearest at {_where(first[1])})")


def _check_start(q, segment_collides, what: str = "start") -> None:
    """The start itself must be free: a segment that does not move is proven free iff it is."""
    if segment_collides is not None and segment_collides(q, q):
        why = _blocked_by(segment_collides, [(q, q)], lead="")
        raise ArmtwinError(f"joint state {_where(q)} collides in the twin{why.replace('( ', '(')}; "
                           f"expected a free {what}")


def _free_near(table, q, radius: int, segment_collides) -> np.ndarray:
    """The free grid states within ``radius`` steps of ``q``, nearest first (within one step
    without a segment check: a longer straight segment is joined only when proven free)."""
    radius = radius if segment_collides is not None else min(radius, 1)
    states = neighbour_states(table.grid, q, radius)
    states = states[~np.asarray(table.collides)[states]]
    if len(states) == 0 and radius == 1:
        raise ArmtwinError(f"joint state {_where(q)} has no free grid state next to it; "
                           "expected a start away from the obstacles (try more bins)")
    if len(states) == 0:
        raise ArmtwinError(f"joint state {_where(q)} has no free grid state within {radius} steps per joint; "
                           "expected a start away from the obstacles (try more bins)")
    return states


def entry_radii(radius: int = ENTRY_RADIUS) -> tuple[int, ...]:
    """The radii the entry search widens through when nothing nearer will do: ``radius``, twice
    and three times it (the straight segments are proven free, however long)."""
    return (int(radius), 2 * int(radius), 3 * int(radius))


def entry_state(table, q, segment_collides=None, reachable=None, *, radius: int = ENTRY_RADIUS,
                tries: int = ENTRY_TRIES) -> int:
    """The free grid state to join from joint state ``q`` (see the module docstring);
    ``reachable`` (S,) bool, when given, admits only states from which the goal can be reached.
    With a segment check, a search that finds none within ``radius`` steps widens
    (:func:`entry_radii`); the error names the widest."""
    grid = table.grid
    q = np.asarray(q, dtype=float)
    _check_start(q, segment_collides)
    radii = entry_radii(radius) if segment_collides is not None else (min(int(radius), 1),)
    blocked: set[int] = set()
    for n, r in enumerate(radii):
        last = n == len(radii) - 1
        try:
            states = _free_near(table, q, r, segment_collides)
        except ArmtwinError:
            if last:
                raise
            continue
        lead = ""
        if reachable is not None:
            n_free = len(states)
            states = states[np.asarray(reachable, dtype=bool)[states]]
            lead = " that leads to the goal"
            if len(states) == 0:
                if not last:
                    continue
                raise ArmtwinError(f"the goal cannot be reached from joint state {_where(q)}: none of the {n_free} "
                                   f"free grid states within {r} steps of it leads there without a collision in this "
                                   "scene")
        tried = states[:tries]
        for s in tried:
            if int(s) in blocked:
                continue
            if segment_collides is None or not segment_collides(q, grid.q(s)):
                return int(s)
            blocked.add(int(s))
        if last:
            why = _blocked_by(segment_collides, [(q, grid.q(s)) for s in tried])
            raise ArmtwinError(f"no free grid state{lead} within {r} steps of joint state {_where(q)} is reachable on a "
                               f"straight segment proven free: the segments to the {len(tried)} nearest are "
                               f"blocked{why}; expected a start with room to move")
    raise AssertionError("unreachable")     # pragma: no cover - the last radius returns or raises


def entry_states(table, q, segment_collides=None, *, radius: int = ENTRY_RADIUS, tries: int = ENTRY_TRIES) -> np.ndarray:
    """Every free grid state among the ``tries`` nearest within ``radius`` steps of ``q`` that a
    straight segment from ``q`` reaches without collision (nearest first); the errors of
    :func:`entry_state` when there is none."""
    grid = table.grid
    q = np.asarray(q, dtype=float)
    _check_start(q, segment_collides)
    tried = _free_near(table, q, radius, segment_collides)[:tries]
    ok = [int(s) for s in tried if segment_collides is None or not segment_collides(q, grid.q(s))]
    if not ok:
        return np.array([entry_state(table, q, segment_collides, radius=radius, tries=tries)])   # raises, naming why
    return np.asarray(ok, dtype=np.int64)


def pose_goal(table, q, segment_collides=None, *, radius: int = ENTRY_RADIUS, tries: int = ENTRY_TRIES) -> np.ndarray:
    """(S,) bool: the free grid states near joint state ``q`` (the ``tries`` nearest within
    ``radius`` steps) from which a straight segment reaches ``q`` without collision — the goal
    region for visiting ``q`` exactly."""
    mask = np.zeros(table.n_states, dtype=bool)
    q = np.asarray(q, dtype=float)
    grid = table.grid
    _check_start(q, segment_collides, "pose")
    tried = _free_near(table, q, radius, segment_collides)[:tries]
    for s in tried:
        if segment_collides is None or not segment_collides(grid.q(s), q):
            mask[s] = True
    if not mask.any():
        why = _blocked_by(segment_collides, [(grid.q(s), q) for s in tried])
        raise ArmtwinError(f"joint state {_where(q)} cannot be joined on a straight segment proven free from any of "
                           f"the {len(tried)} nearest free grid states within {radius} steps{why}; expected a pose "
                           "away from the obstacles (try more bins)")
    return mask


def plan_path(table, goal_mask, start_q, *, planner: str = "shortest", segment_collides=None,
              max_steps: int | None = None) -> np.ndarray:
    """Grid states from the entry state of ``start_q`` into ``goal_mask`` (a single state if the
    entry state is a goal already). Raises ArmtwinError when no collision-free path exists."""
    return _Plan(table, goal_mask, planner, segment_collides, max_steps).grid_path(start_q)


class _Plan:
    """One goal's plan on a table (values and policy), asked from one start or several."""

    def __init__(self, table, goal_mask, planner, segment_collides, max_steps):
        self.table, self.seg = table, segment_collides
        self.goal = np.asarray(goal_mask, dtype=bool)
        self.out = outcomes(table, self.goal)
        self.res = plan(planner, table.next_state, self.out)
        self.reachable = self.goal | (self.res.value > 0)
        self.steps = 4 * int(np.sum(table.grid.bins)) if max_steps is None else int(max_steps)

    def grid_path(self, start_q) -> np.ndarray:
        s0 = entry_state(self.table, start_q, self.seg, reachable=self.reachable)
        if self.goal[s0]:
            return np.array([s0])
        path = rollout(self.res.policy, self.table.next_state, self.out, s0, self.steps)
        if len(path) < 2 or self.out[path[-2], self.res.policy[path[-2]]] != SUCCESS:
            raise ArmtwinError(f"the target cannot be reached from {_where(start_q)} without a collision in this scene")
        return path

    def back_along(self, start_q, trail, first: ArmtwinError) -> np.ndarray:
        """Joint path from ``start_q`` back along ``trail`` (oldest first) to its latest point
        from which the goal can be planned to, then into the goal; ``first`` is raised when no
        point of it will do, or a segment of the way back is not proven free."""
        back = [np.asarray(start_q, dtype=float)]
        for k in range(len(trail) - 1, -1, -1):
            q = np.asarray(trail[k], dtype=float)
            if self.seg is not None and self.seg(back[-1], q):
                break                            # the way back itself is blocked here
            back.append(q)
            try:
                path = self.grid_path(q)
            except ArmtwinError:
                continue
            return np.vstack([np.asarray(back), self.table.grid.q(path)])
        raise first


def plan_joint_path(table, goal_mask, start_q, *, planner: str = "shortest", segment_collides=None,
                    max_steps: int | None = None, trail=None) -> np.ndarray:
    """Joint path (N, 3) from ``start_q`` (its first row) through the table into ``goal_mask``:
    :func:`plan_path` from ``start_q``, and when no grid state near it leads to the goal (a
    refined pose or a proven entry can join two parts of the grid that its moves do not), back
    along ``trail`` — the joint states the arm came along, oldest first, each joined to the next
    by a straight segment (re-proven on the way back) — to its latest point from which one does:
    the arm leaves the way it came."""
    start_q = np.asarray(start_q, dtype=float)
    p = _Plan(table, goal_mask, planner, segment_collides, max_steps)
    try:
        return np.vstack([start_q, table.grid.q(p.grid_path(start_q))])
    except ArmtwinError as exc:
        if trail is None or len(trail) == 0:
            raise
        return p.back_along(start_q, trail, exc)


def path_to_pose(table, q_from, q_goal, *, planner: str = "shortest", segment_collides=None,
                 max_steps: int | None = None, trail=None) -> np.ndarray:
    """Joint path (N, 3) from ``q_from`` through the table to exactly ``q_goal`` (``q_from`` its
    first row, ``q_goal`` its last): straight there within one grid step when the segment is
    free, else planned into :func:`pose_goal` of ``q_goal`` (:func:`plan_joint_path`, ``trail``
    the way the arm came)."""
    q_from, q_goal = np.asarray(q_from, dtype=float), np.asarray(q_goal, dtype=float)
    if np.abs(q_from - q_goal).max() < 1e-12:
        return q_goal[None].copy()
    near = np.all(np.abs(q_from - q_goal) <= table.grid.step_size + 1e-12)
    if near and (segment_collides is None or not segment_collides(q_from, q_goal)):
        return np.vstack([q_from, q_goal])
    path = plan_joint_path(table, pose_goal(table, q_goal, segment_collides), q_from, planner=planner,
                           segment_collides=segment_collides, max_steps=max_steps, trail=trail)
    return np.vstack([path, q_goal])
