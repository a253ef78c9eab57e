"""Heuristics for the lattice search (numpy only): joint distance, and a breadth-first distance
over a voxel grid of the free workspace that knows the scene.

A heuristic maps joint states ``Q (k, n)`` to lower bounds ``(k,)`` of the cost still to go, in
the search's metric ``sum_j w_j |dq_j|`` (:func:`armtwin.rl.lattice.joint_distance`).

- :func:`joint_heuristic`: the metric's distance to the nearest exact goal state. Admissible and
  consistent (a triangle inequality), so weighted A* with it is ``epsilon``-optimal.
- :func:`workspace_heuristic`: the scene-aware one of search-based arm planners (SBPL's 3D
  breadth-first heuristic). A :class:`VoxelField` holds, for every voxel of the workspace, the
  number of 26-connected hops to the goal through free voxels; the TCP at ``x`` then has to
  travel at least ``d(x) = max(|x - goal| - radius, r (hops(x) - 1))`` metres (``r``: the voxel
  size). Why: cut a free TCP path of length ``L`` into pieces of length ``r``; the ends of a
  piece lie in the same or 26-adjacent voxels, and in free ones if a voxel is marked occupied
  only when it lies wholly inside an obstacle (``conservative`` occupancy, as
  :func:`armtwin.twin.voxels.scene_occupancy` builds by default), so ``hops <= ceil(L / r)``,
  i.e. ``L > r (hops - 1)``. The joints then need a cost of at least ``d / v`` with
  ``v = max_j rates[j] / w_j`` (:func:`tcp_rates`: a bound on how fast the TCP moves per unit of
  each joint in *every* state, from the kinematic chain). So ``workspace_heuristic`` at
  ``inflation=1`` is admissible for conservative occupancy of a box holding every TCP position
  (:func:`reach_box`) — voxels the goal cannot be reached from give ``inf`` — but not consistent:
  one move can lower the hop bound by one voxel more than the TCP moved. ``inflation > 1`` (or
  occupancy inflated by the voxel's half-diagonal, SBPL's choice: a voxel touching an obstacle is
  blocked) trades that bound for fewer expansions; for non-conservative occupancy an unreached
  voxel falls back to the straight distance instead of ``inf``.
- :func:`max_heuristic`: the largest of several (admissible if each is).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from armtwin.errors import ArmtwinError

Heuristic = Callable[[np.ndarray], np.ndarray]


def joint_heuristic(goals, weights=None) -> Heuristic:
    """``min_k sum_j w_j |q_j - goals[k, j]|`` for joint states ``Q (m, n)``."""
    G = np.atleast_2d(np.asarray(goals, dtype=float))
    w = np.ones(G.shape[1]) if weights is None else np.asarray(weights, dtype=float).reshape(G.shape[1])

    def h(Q: np.ndarray) -> np.ndarray:
        Q = np.asarray(Q, dtype=float)
        if len(G) == 1:
            return (w * np.abs(Q - G[0])).sum(axis=-1)
        return (w * np.abs(Q[:, None, :] - G[None])).sum(axis=-1).min(axis=1)

    return h


def max_heuristic(*heuristics: Heuristic) -> Heuristic:
    """The elementwise maximum of several heuristics."""
    if not heuristics:
        raise ArmtwinError("max_heuristic needs at least one heuristic")

    def h(Q: np.ndarray) -> np.ndarray:
        out = np.asarray(heuristics[0](Q), dtype=float)
        for other in heuristics[1:]:
            out = np.maximum(out, np.asarray(other(Q), dtype=float))
        return out

    return h


# ------------------------------------------------------------------------------ TCP speed bounds
def _chain_points(model, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At ``q0``, base frame: (nq, 3) the origin of each movable joint's child frame (on its axis
    for a revolute joint), (nq, 3) each joint's unit axis and (3,) the TCP."""
    frames = [model.link_frame(q0, j.child) for j in model.joints]
    pts = np.array([T[:3, 3] for T in frames]).reshape(model.nq, 3)
    axes = np.array([T[:3, :3] @ np.asarray(j.axis, dtype=float) for T, j in zip(frames, model.joints)])
    axes = axes.reshape(model.nq, 3) / np.linalg.norm(axes.reshape(model.nq, 3), axis=1, keepdims=True)
    return pts, axes, np.asarray(model.tcp(q0), dtype=float)


def _chain_bounds(model, lower, upper):
    """The chain's points at ``q0`` (the zero state clipped into the limits), ``seg[k]`` (a bound of
    ``|p_k - p_{k-1}|`` in every state, k >= 1), ``tail`` (``|tcp - p_last|``), each joint's travel
    from ``q0`` (0 for a revolute one) and which joints are prismatic."""
    lo = np.asarray(model.lower if lower is None else lower, dtype=float)
    hi = np.asarray(model.upper if upper is None else upper, dtype=float)
    q0 = np.clip(np.zeros(model.nq), lo, hi)
    pts, axes, tcp = _chain_points(model, q0)
    prismatic = np.array([t == "prismatic" for t in model.joint_types], dtype=bool)
    travel = np.where(prismatic, np.maximum(np.abs(hi - q0), np.abs(lo - q0)), 0.0)
    seg = np.zeros(model.nq)
    for k in range(1, model.nq):
        seg[k] = float(np.linalg.norm(pts[k] - pts[k - 1])) + travel[k]
    # off[j]: the distance of p_{j+1} (or the TCP, for the last joint) from joint j's axis, fixed
    # on link j (a prismatic joint j + 1 adds its travel)
    nxt = np.vstack([pts[1:], tcp[None]])
    d = nxt - pts
    off = np.linalg.norm(d - (d * axes).sum(axis=1, keepdims=True) * axes, axis=1)
    off[:-1] += travel[1:]
    return pts, seg, float(np.linalg.norm(tcp - pts[-1])), travel, prismatic, off


def tcp_rates(model, lower=None, upper=None) -> np.ndarray:
    """(nq,) per joint, a bound on how far the TCP moves per unit of that joint (m/rad; 1 for a
    prismatic joint) in every joint state within ``lower .. upper`` (default the model's limits).

    A revolute joint ``j`` moves the TCP at its distance from the axis per radian, and along the
    chain that is at most ``dist(p_{j+1}, axis j) + sum_{k>j+1} |p_k - p_{k-1}| + |tcp - p_last|``
    (``p_k`` on joint k's axis): each term is between two points fixed to one link (a prismatic
    joint ``k`` adds its travel)."""
    _, seg, tail, _, prismatic, off = _chain_bounds(model, lower, upper)
    n = model.nq
    return np.array([1.0 if prismatic[j] else float(off[j]) + (float(seg[j + 2:].sum()) + tail if j < n - 1 else 0.0)
                     for j in range(n)])


def reach_box(model, lower=None, upper=None, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)): a base-frame box holding every TCP position within the limits: the ball
    around the first joint's point ``p_0`` of radius ``sum_k seg[k] + tail`` (plus the first joint's
    travel if it is prismatic), grown by ``margin`` (m)."""
    pts, seg, tail, travel, _, _ = _chain_bounds(model, lower, upper)
    radius = float(seg[1:].sum()) + tail + float(travel[0]) + float(margin)
    return pts[0] - radius, pts[0] + radius


# ------------------------------------------------------------------------------ voxel BFS
def _dilate26(mask: np.ndarray) -> np.ndarray:
    """``mask`` grown by one voxel in the 26-neighbourhood (a 3 x 3 x 3 cube, separable)."""
    out = mask.copy()
    for axis in range(3):  # xyz
        grown = out.copy()
        lead = [slice(None)] * 3
        tail = [slice(None)] * 3
        lead[axis], tail[axis] = slice(1, None), slice(None, -1)
        grown[tuple(lead)] |= out[tuple(tail)]
        grown[tuple(tail)] |= out[tuple(lead)]
        out = grown
    return out


class VoxelField:
    """Breadth-first hop counts to a goal over the free voxels of a workspace grid.

    ``occupied`` (X, Y, Z) bool: voxel ``(i, j, k)`` spans ``origin + (i, j, k) * resolution``
    to one ``resolution`` more (m, base frame). ``goal`` (3,) and ``radius`` (m): the goal ball;
    every free voxel meeting it starts at 0 hops. ``conservative``: occupied voxels lie wholly
    inside obstacles (then an unreached voxel cannot reach the goal: ``inf``).
    """

    def __init__(self, occupied, origin, resolution: float, goal, radius: float = 0.0, *,
                 conservative: bool = True) -> None:
        occ = np.asarray(occupied, dtype=bool)
        if occ.ndim != 3 or min(occ.shape) < 1:
            raise ArmtwinError(f"occupancy must be a 3-D boolean array; got shape {occ.shape}")
        self.occupied = occ
        self.origin = np.asarray(origin, dtype=float).reshape(3)
        self.resolution = float(resolution)
        if not self.resolution > 0:
            raise ArmtwinError(f"voxel resolution must be > 0 m; got {resolution}")
        self.goal = np.asarray(goal, dtype=float).reshape(3)
        self.radius = float(radius)
        self.conservative = bool(conservative)
        self.hops = self._bfs()

    def centres(self) -> np.ndarray:
        """(X, Y, Z, 3) voxel centres."""
        axes = [self.origin[a] + (np.arange(self.occupied.shape[a]) + 0.5) * self.resolution for a in range(3)]  # xyz
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def _bfs(self) -> np.ndarray:
        free = ~self.occupied
        half_diag = 0.5 * np.sqrt(3.0) * self.resolution
        seed = free & (np.linalg.norm(self.centres() - self.goal, axis=-1) <= self.radius + half_diag)
        hops = np.full(self.occupied.shape, -1, dtype=np.int32)
        hops[seed] = 0
        visited, frontier, k = seed.copy(), seed, 0
        while frontier.any():
            k += 1
            frontier = _dilate26(frontier) & free & ~visited
            hops[frontier] = k
            visited |= frontier
        return hops

    def index(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Voxel indices (k, 3) of points (k, 3) and whether each lies inside the grid."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        idx = np.floor((P - self.origin) / self.resolution).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < np.array(self.occupied.shape)), axis=1)
        return np.where(inside[:, None], idx, 0), inside

    def lower_bound(self, points) -> np.ndarray:
        """(k,) m: how far the TCP at each point must at least travel to the goal ball (see the
        module docstring): the straight distance and ``r (hops - 1)``; ``inf`` where a conservative
        field says the goal cannot be reached."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        straight = np.maximum(np.linalg.norm(P - self.goal, axis=1) - self.radius, 0.0)
        idx, inside = self.index(P)
        hops = np.where(inside, self.hops[idx[:, 0], idx[:, 1], idx[:, 2]], -1)
        occ = np.where(inside, self.occupied[idx[:, 0], idx[:, 1], idx[:, 2]], False)
        out = np.maximum(straight, self.resolution * np.maximum(hops - 1, 0))
        if self.conservative:
            out = np.where(inside & (hops < 0) & ~occ, np.inf, out)
        return out


def workspace_heuristic(tcp: Callable[[np.ndarray], np.ndarray], field: VoxelField, rates, weights=None,
                        inflation: float = 1.0) -> Heuristic:
    """``inflation * field.lower_bound(tcp(Q)) / max_j(rates[j] / weights[j])`` (see the module
    docstring): ``tcp(Q (k, n)) -> (k, 3)`` the TCP positions, ``rates`` from :func:`tcp_rates`."""
    r = np.asarray(rates, dtype=float).reshape(-1)
    w = np.ones_like(r) if weights is None else np.asarray(weights, dtype=float).reshape(r.shape)
    speed = float(np.max(r / w))
    if not speed > 0:
        raise ArmtwinError(f"TCP rates must include a positive one; got {r.tolist()}")
    scale = float(inflation) / speed

    def h(Q: np.ndarray) -> np.ndarray:
        return scale * field.lower_bound(np.asarray(tcp(np.asarray(Q, dtype=float))).reshape(-1, 3))

    return h
