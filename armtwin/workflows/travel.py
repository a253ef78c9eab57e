"""Moving an arm between exact joint states or onto TCP targets through a transition table.

Every workflow that drives an arm (the demo, a measurement campaign, pick-and-place) plans the
same way: join the table at a free grid state next to the arm (:func:`armtwin.rl.paths.entry_state`),
follow the planner into a goal region — the grid states that reach an exact joint state on a
checked straight segment (:func:`armtwin.rl.paths.pose_goal`), or for a TCP target those that
reach one of its free IK branches so (:mod:`armtwin.rl.approach`) — and finish on the exact
joint state. The
joint path then runs on the arm through the safety layer (:func:`armtwin.bridge.execute_path`). A path planned elsewhere (a task file, a joint path)
starts where the arm stands through :func:`path_from`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from armtwin.errors import ArmtwinError

if TYPE_CHECKING:
    from armtwin.rl import Grid


def path_to_pose(table, twin, q_from, q_goal, *, planner: str = "shortest", trail=None) -> np.ndarray:
    """Joint path (N, nq) from ``q_from`` through the table to exactly ``q_goal`` (its last row);
    ``q_goal`` must be collision-free in ``twin``. ``trail``: the joint states the arm came along
    (oldest first), to go back along when no grid state near it leads on
    (:func:`armtwin.rl.paths.plan_joint_path`)."""
    from armtwin.rl.paths import path_to_pose as plan_to_pose
    from armtwin.rl.pickplace import segment_checker

    ps = twin.params
    q_goal = ps.check_q(q_goal, "pose")
    if twin.in_collision(q_goal):
        raise ArmtwinError(f"pose {np.round(q_goal, 4).tolist()} collides in the twin ({twin.contacts(q_goal)}); "
                           "expected a collision-free pose")
    q_from = np.clip(np.asarray(q_from, dtype=float), ps.lower, ps.upper)
    return plan_to_pose(table, q_from, q_goal, planner=planner, segment_collides=segment_checker(twin), trail=trail)


def path_to_target(table, twin, q_from, target, tolerance, *, planner: str = "shortest",
                   trail=None) -> tuple[np.ndarray, bool]:
    """Joint path from ``q_from`` onto TCP ``target``: ``(path (N, nq), exact)``. With the exact
    final approach (:mod:`armtwin.rl.approach`) the path plans into the grid states that join a
    free IK branch of the target on a proven-free segment and ends on that branch (``exact``
    True: the TCP error is the IK's, within 0.5 mm). Where no branch joins the grid reachably
    from ``q_from`` (a twin whose verdicts are provisional may find none), into the grid states
    within ``tolerance`` of the target, then onto it by the IK refinement when that is
    collision-free (``exact`` True only then). ``trail`` as for :func:`path_to_pose`."""
    from armtwin.rl import goal_states
    from armtwin.rl.approach import exact_region
    from armtwin.rl.paths import plan_joint_path
    from armtwin.rl.pickplace import REFINE_STEPS, refine_ik, segment_checker

    ps = twin.params
    seg = segment_checker(twin)
    q_from = np.clip(np.asarray(q_from, dtype=float), ps.lower, ps.upper)
    try:
        approach = exact_region(twin, table.grid, table.collides, target, what="target")
        path_q = plan_joint_path(table, approach.mask, q_from, planner=planner, segment_collides=seg, trail=trail)
        return approach.finish(path_q, int(table.grid.nearest(path_q[-1]))), True
    except ArmtwinError:
        pass                                 # the tolerance region and the refinement, as before
    path_q = plan_joint_path(table, goal_states(table, target, tolerance), q_from, planner=planner,
                             segment_collides=seg, trail=trail)
    q_ik, refined = refine_ik(twin, path_q[-1], target, max_move=REFINE_STEPS * table.grid.step_size)
    return (np.vstack([path_q, q_ik]) if refined else path_q), refined


def reachable_from(table, twin, q_start, *, among=None, at_least: int = 1) -> np.ndarray:
    """(S,) bool: the grid states connected by collision-free moves to a state joined from
    ``q_start`` on a proven-free segment — every part of the grid's free graph with a member
    among the free states within :data:`armtwin.rl.paths.ENTRY_RADIUS` steps that such a segment
    reaches (up to :data:`~armtwin.rl.paths.ENTRY_TRIES` tried per part, nearest first), so an
    arm in a small pocket of the grid next to a large part reaches that too. The search widens
    (:func:`armtwin.rl.paths.entry_radii`) until ``at_least`` of the states ``among`` (S,) bool
    (default: any) are reached."""
    from armtwin.rl.paths import ENTRY_TRIES, entry_radii, entry_state, neighbour_states
    from armtwin.rl.pickplace import segment_checker

    seg = segment_checker(twin)
    q = np.clip(np.asarray(q_start, dtype=float), twin.params.lower, twin.params.upper)
    labels = _parts(table)
    among = np.ones(table.n_states, dtype=bool) if among is None else np.asarray(among, dtype=bool)
    seeds: list[int] = []
    done: set[int] = set()
    reach = np.zeros(table.n_states, dtype=bool)
    if seg(q, q):
        entry_state(table, q, seg)          # raises: the start collides, and with what
    for radius in entry_radii():
        near = neighbour_states(table.grid, q, radius)
        near = near[~np.asarray(table.collides)[near]]
        for part in dict.fromkeys(labels[near].tolist()):
            if part in done:
                continue
            done.add(part)
            for s in near[labels[near] == part][:ENTRY_TRIES]:
                if not seg(q, table.grid.q(s)):
                    seeds.append(int(s))
                    break
        if seeds:
            reach = _component(table, np.asarray(seeds, dtype=np.int64))
            if int((reach & among).sum()) >= at_least:
                break
    if not seeds:                       # none: the error that says why
        reach = _component(table, np.array([entry_state(table, q, seg)], dtype=np.int64))
    return reach


def _parts(table) -> np.ndarray:
    """(S,) the label of each state's part of the free graph (moves either way; colliding states
    are parts of their own)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ok = ~table.failure_mask()
    rows = np.repeat(np.arange(table.n_states), ok.shape[1]).reshape(ok.shape)[ok]
    cols = np.asarray(table.next_state)[ok]
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(table.n_states,) * 2)
    return connected_components(graph, directed=True, connection="weak")[1]


def _component(table, seeds) -> np.ndarray:
    ok = ~table.failure_mask()
    seen = np.zeros(table.n_states, dtype=bool)
    seen[seeds] = True
    front = np.asarray(seeds, dtype=np.int64)
    while len(front):
        nxt = table.next_state[front][ok[front]]
        nxt = np.unique(nxt[~seen[nxt]])
        seen[nxt] = True
        front = nxt
    return seen


def poses_reachable(table, twin, poses, q_start) -> np.ndarray:
    """(N,) bool: which joint states ``poses`` (N, nq) the arm can visit from ``q_start``: collision-free,
    and joined on a proven-free straight segment from a grid state of the start's free component
    (the nearest few within a few grid steps, :data:`armtwin.rl.paths.ENTRY_RADIUS`)."""
    from armtwin.rl.paths import ENTRY_RADIUS, ENTRY_TRIES, neighbour_states
    from armtwin.rl.pickplace import segment_checker

    comp = reachable_from(table, twin, q_start)
    seg = segment_checker(twin)
    poses = np.asarray(poses, dtype=float)
    collides, _ = twin.check_batch(poses)
    out = np.zeros(len(poses), dtype=bool)
    for i in np.flatnonzero(~collides):
        near = neighbour_states(table.grid, poses[i], ENTRY_RADIUS)
        for s in near[comp[near]][:ENTRY_TRIES]:
            if not seg(table.grid.q(s), poses[i]):
                out[i] = True
                break
    return out


def arm_q(arm) -> np.ndarray:
    """Where the arm stands: its first valid joint feedback through the safety layer (a
    :class:`~armtwin.bridge.SafeArm` stops the arm and raises when none comes)."""
    while True:
        state = arm.read()
        if state.valid:
            return np.asarray(state.q, dtype=float).copy()
        arm.backend.sleep(arm.period)


def path_from(twin, q_arm, path_q, *, table=None, bins: "int | tuple | Grid" = 24, cache_dir=None,
              planner: str = "shortest") -> tuple[np.ndarray, int]:
    """``(joint path, lead)``: the path that brings the arm from where it stands, ``q_arm``, onto
    ``path_q`` (N, nq) and follows it — the first ``lead`` rows come before ``path_q[0]``: none
    when the arm stands on it, a straight segment proven free when there is one, else a path
    planned on the twin's table (``table``, or one of the grid ``bins``: a Grid or bins per joint,
    filled or cached; an arm the fast table fill cannot model: straight lines through home,
    :func:`armtwin.workflows.measure_campaign.straight_leg`)."""
    from armtwin.rl import Grid, build_table
    from armtwin.rl.pickplace import segment_checker

    ps = twin.params
    path_q = np.asarray(path_q, dtype=float)
    q_arm = np.clip(np.asarray(q_arm, dtype=float), ps.lower, ps.upper)
    if np.abs(q_arm - path_q[0]).max() <= 1e-9:
        return path_q, 0
    if not segment_checker(twin)(q_arm, path_q[0]):
        return np.vstack([q_arm, path_q]), 1
    if table is None:
        from armtwin.rl.table import fast_fill_applies

        if not fast_fill_applies(twin):      # no table of this arm to plan on: straight lines, through home if need be
            from .measure_campaign import straight_leg

            lead = straight_leg(twin, q_arm, path_q[0])
            return np.vstack([lead[:-1], path_q]), len(lead) - 1
        grid = bins if isinstance(bins, Grid) else Grid.for_robot(ps, bins)
        table = build_table(twin, grid, cache_dir=cache_dir, progress=False)
    lead = path_to_pose(table, twin, q_arm, path_q[0], planner=planner)
    return np.vstack([lead[:-1], path_q]), len(lead) - 1


def settle_tolerance(ps, tcp_m: float) -> np.ndarray:
    """Per-joint settling tolerances that keep the TCP within about ``tcp_m`` of where it
    settles: ``tcp_m`` for a prismatic joint, ``tcp_m`` over the arm's total length (a bound on
    the TCP's lever about any axis; a URDF robot's: its chain's origin translations and prismatic
    travel) for a revolute one."""
    if getattr(ps, "family", None) is not None:
        lever = float(np.sum(np.abs(ps.p)))
    else:
        chain = ps.model().chain
        lever = float(sum(np.linalg.norm(j.origin[:3, 3]) + (max(abs(j.lower), abs(j.upper))
                          if j.type == "prismatic" else 0.0) for j in chain))
    lever = max(lever, 1e-3)
    return np.array([tcp_m if t == "prismatic" else tcp_m / lever for t in ps.joint_types])
