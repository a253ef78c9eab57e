"""The exact final approach: every plan ends *at* its TCP target, not at the nearest grid state.

A grid decides how the arm gets near a target; the last step is a straight joint segment from a
grid state next to an inverse-kinematics solution onto that solution, proven free as every
segment off the grid is (:mod:`armtwin.rl.segment`, through ``segment_collides(q_a, q_b) ->
bool``). The TCP error at the target is then the IK's (at most
:data:`armtwin.rl.ik.IK_TOLERANCE_M`, 0.5 mm), not the grid's resolution.

- :func:`exact_goal` finds the IK branches of a target on the robot's model
  (:func:`armtwin.rl.ik.ik_branches`, every seed), keeps the collision-free ones in the
  caller's twin and orders them nearest the home pose first (:class:`ExactGoal`); no free branch
  is the error "reachable only in collision".
- :func:`approach_states` (arrays and callables only) gives, for any grid, the free grid states
  that join one of those branches on a proven-free straight segment — the nearest
  :data:`~armtwin.rl.paths.ENTRY_TRIES` free states within :data:`~armtwin.rl.paths.ENTRY_RADIUS`
  steps of each branch, as :func:`armtwin.rl.paths.pose_goal` joins one exact pose — and which
  branch each joins (:class:`Approach`). A table planner plans into that goal region; the path
  then ends on the branch (:meth:`Approach.finish`). None at all is the error "no free IK branch
  connects to the grid", naming what blocks the segments.

The same goal region serves the table planners (``train``, the environments' ``exact=True``),
the travel of a workflow onto a TCP target (:func:`armtwin.workflows.travel.path_to_target`)
and, as exact joint goals, the lattice search (:class:`armtwin.rl.lattice.JointGoals`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec

from .ik import IK_TOLERANCE_M, ik_branches
from .paths import ENTRY_RADIUS, ENTRY_TRIES, _blocked_by, neighbour_states

#: IK seeds per target (the home pose first): enough to find every branch of a 3-joint arm
#: and a spread of a redundant arm's
EXACT_SEEDS = 48


@dataclass(frozen=True)
class ExactGoal:
    """The collision-free IK branches of a TCP ``target``: ``q (K, n)`` in order of preference
    (nearest the home pose first), ``error (K,)`` m (each within ``tolerance``); ``found``: how
    many distinct branches the IK found, free or not."""

    target: np.ndarray
    q: np.ndarray
    error: np.ndarray
    found: int
    tolerance: float = IK_TOLERANCE_M

    def __len__(self) -> int:
        return len(self.q)


def exact_goal(twin, target, *, what: str = "goal", n_seeds: int = EXACT_SEEDS, extra=None) -> ExactGoal:
    """The free IK branches of ``target`` for ``twin``'s robot (see the module docstring; the
    twin's held object counts). ``extra`` (k, n): joint states known to reach the target (e.g.
    :func:`armtwin.rl.targets.check_target`'s), added when the IK's seeds missed them. Raises
    ArmtwinError when no branch is collision-free."""
    ps = twin.params
    model = ps.model()
    t = np.asarray(target, dtype=float).reshape(-1)
    br = ik_branches(model, t, home=ps.home, n_seeds=n_seeds)
    Q, err = br.q, br.error
    if extra is not None:
        E = np.atleast_2d(np.asarray(extra, dtype=float))
        e_err = np.linalg.norm(np.asarray(model.tcp(E)).reshape(len(E), -1) - t, axis=1)
        keep = [i for i in range(len(E)) if e_err[i] <= IK_TOLERANCE_M
                and not any(np.abs(E[i] - q).max() < 1e-6 for q in Q)]
        Q, err = np.vstack([Q.reshape(-1, model.nq), E[keep]]), np.concatenate([err, e_err[keep]])
    free = np.array([not twin.in_collision(q) for q in Q], dtype=bool) if len(Q) else np.zeros(0, dtype=bool)
    if not free.any():
        where = f"{what} {fmt_vec(t)} m"
        if len(Q) == 0:
            raise ArmtwinError(f"{where} is out of reach of {ps.name}: the nearest point its IK reaches is "
                               f"{1000 * br.nearest_error:.1f} mm away; expected a point inside the workspace")
        raise ArmtwinError(f"{where} is reachable only in collision: all {len(Q)} IK branches of {ps.name} that "
                           "put the TCP there collide; expected a target the arm can reach freely")
    return ExactGoal(target=t, q=Q[free].copy(), error=err[free].copy(), found=len(Q))


@dataclass(frozen=True)
class Approach:
    """The exact final approach on a grid: ``mask (S,)`` the free grid states that join a branch
    of ``goal`` on a proven-free straight segment, ``branch (S,)`` which one (-1 elsewhere)."""

    goal: ExactGoal
    mask: np.ndarray
    branch: np.ndarray

    @property
    def n_states(self) -> int:
        return int(self.mask.sum())

    def q_exact(self, s: int) -> np.ndarray:
        """The branch grid state ``s`` joins (ArmtwinError when it joins none)."""
        k = int(self.branch[int(s)])
        if k < 0:
            raise ArmtwinError(f"grid state {int(s)} does not join the exact goal; expected a state of the "
                               "approach's goal region")
        return self.goal.q[k]

    def finish(self, path_q, s_last: int) -> np.ndarray:
        """``path_q`` (N, n), which ends on grid state ``s_last``, with the branch appended."""
        return np.vstack([np.asarray(path_q, dtype=float), self.q_exact(s_last)[None]])

    def arrays(self) -> dict:
        """What a policy file stores: ``approach_q (K, n)`` and ``approach_branch`` (one per goal
        state, in the order of ``np.flatnonzero(mask)``)."""
        return {"approach_q": np.asarray(self.goal.q, dtype=np.float64),
                "approach_branch": self.branch[self.mask].astype(np.int16)}


def approach_states(grid, collides, goal: ExactGoal, segment_collides, *, radius: int = ENTRY_RADIUS,
                    tries: int = ENTRY_TRIES, usable=None) -> Approach:
    """The grid states that join ``goal``'s branches (see the module docstring): for every branch,
    the ``tries`` nearest free states (``collides (S,)``; also accepted by ``usable (S,)`` bool,
    when given) within ``radius`` steps per joint from which ``segment_collides`` proves the
    straight segment onto the branch free. A state that joins several branches keeps the one it
    is nearest in joint space. Raises ArmtwinError naming what blocks the segments when no state
    joins any branch."""
    collides = np.asarray(collides, dtype=bool)
    S = int(grid.n_states)
    best = np.full(S, np.inf)
    branch = np.full(S, -1, dtype=np.int64)
    blocked: list[tuple[np.ndarray, np.ndarray]] = []
    tried = 0
    for k, q in enumerate(goal.q):
        near = neighbour_states(grid, q, radius)
        near = near[~collides[near]]
        if usable is not None:
            near = near[np.asarray(usable, dtype=bool)[near]]
        for s in near[:tries]:
            q_s = grid.q(int(s))
            tried += 1
            d = float(np.abs(q_s - q).sum())
            if d >= best[s]:
                continue                     # joins a nearer branch already
            if segment_collides(q_s, q):
                blocked.append((q_s, q))
                continue
            best[s], branch[s] = d, k
    mask = branch >= 0
    if not mask.any():
        where = f"{fmt_vec(goal.target)} m"
        why = _blocked_by(segment_collides, blocked[:tries]) if blocked else ""
        if tried == 0:
            raise ArmtwinError(f"no free IK branch of {where} connects to the grid: none of its {len(goal)} free "
                               f"branches has a free grid state within {radius} steps per joint; expected a target "
                               "away from the obstacles (try more bins)")
        raise ArmtwinError(f"no free IK branch of {where} connects to the grid: the straight segments from the "
                           f"{tried} nearest free grid states onto its {len(goal)} free branches are all blocked"
                           f"{why}; expected a target with room around it (try more bins)")
    return Approach(goal=goal, mask=mask, branch=branch.astype(np.int16))


def approach_from_arrays(grid, goal_mask, target, q, branch, tcp, *, where: str = "file") -> Approach:
    """The :class:`Approach` a policy file stores (:meth:`Approach.arrays`), checked: ``q (K, n)``
    finite, every branch's TCP (``tcp(Q) -> (K, 3)``, the stored robot's model) within the IK
    tolerance of ``target``, one branch index per goal state. ValueError names what is wrong."""
    q = np.asarray(q)
    branch = np.asarray(branch)
    n = len(grid.lower)
    if q.dtype.kind != "f" or q.ndim != 2 or q.shape[1] != n or len(q) == 0 or not np.all(np.isfinite(q)):
        raise ValueError(f"approach_q holds {q.dtype} of shape {q.shape}; expected finite joint states (K, {n})")
    if np.any(q < grid.lower - 1e-9) or np.any(q > grid.upper + 1e-9):
        raise ValueError("approach_q lies outside the grid's joint range")
    err = np.linalg.norm(np.asarray(tcp(q), dtype=float).reshape(len(q), -1) - np.asarray(target, dtype=float), axis=1)
    if not np.all(err <= IK_TOLERANCE_M + 1e-9):
        raise ValueError(f"approach_q's TCP misses the goal by up to {1000 * float(err.max()):.3g} mm; expected "
                         f"IK solutions within {1000 * IK_TOLERANCE_M:g} mm of it")
    goals = np.flatnonzero(np.asarray(goal_mask, dtype=bool))
    if branch.dtype.kind not in "iu" or branch.shape != goals.shape or branch.min() < 0 or branch.max() >= len(q):
        raise ValueError(f"approach_branch must give one branch 0..{len(q) - 1} per goal state ({len(goals)}); got "
                         f"{branch.dtype} of shape {branch.shape}")
    full = np.full(int(grid.n_states), -1, dtype=np.int16)
    full[goals] = branch.astype(np.int16)
    eg = ExactGoal(target=np.asarray(target, dtype=float), q=q.astype(np.float64), error=err, found=len(q))
    return Approach(goal=eg, mask=np.asarray(goal_mask, dtype=bool).copy(), branch=full)


def max_tcp_error(approach: Approach) -> float:
    """m: the largest TCP error of the branches the goal region joins."""
    used = np.unique(approach.branch[approach.mask])
    return float(np.max(approach.goal.error[used])) if used.size else float("nan")


def exact_region(twin, grid, collides, target, *, what: str = "goal", usable=None, extra=None) -> Approach:
    """:func:`approach_states` of ``target``'s free branches in ``twin`` (:func:`exact_goal`), the
    segments proven by the twin's clearance (:func:`armtwin.rl.pickplace.segment_checker`)."""
    from .pickplace import segment_checker

    goal = exact_goal(twin, target, what=what, extra=extra)
    return approach_states(grid, collides, goal, segment_checker(twin), usable=usable)


def robust_approach(approach: Approach, grid, ps, scene, samples: int, seed: int, threshold: float, *,
                    per_move: int = 8) -> Approach:
    """``approach`` without the states whose straight segment onto their branch (``per_move``
    samples along it, the branch included) collides in more than ``threshold`` of ``samples``
    twins drawn from ``ps``'s length uncertainty (:func:`armtwin.rl.uncertainty.state_probabilities`,
    seeded by ``seed`` as the sampled tables are). ArmtwinError when none is left."""
    from .uncertainty import state_probabilities

    states = np.flatnonzero(approach.mask)
    t = np.linspace(0.0, 1.0, per_move + 1)[1:]
    A = grid.q(states)                                                   # (G, n)
    B = approach.goal.q[approach.branch[states]]
    dense = (A[:, None, :] + t[None, :, None] * (B - A)[:, None, :]).reshape(-1, A.shape[1])
    p = state_probabilities(ps, scene, dense, samples, seed).reshape(len(states), per_move).max(axis=1)
    keep = p <= threshold + 1e-12
    if not keep.any():
        raise ArmtwinError(f"all {len(states)} exact final approaches collide in more than {threshold:g} of the "
                           f"{samples} sampled twins")
    mask = np.zeros_like(approach.mask)
    mask[states[keep]] = True
    branch = np.where(mask, approach.branch, -1).astype(np.int16)
    return Approach(goal=approach.goal, mask=mask, branch=branch)
