"""An independent check of the arm against solids: the arm's collision shapes from its URDF text
alone (yourdfpy parses it, the forward kinematics is composed here in numpy from the joints'
origins and axes), points on those shapes, and inside tests by trimesh (ray tests on the mesh)
or a plane. Nothing here uses PyBullet, armtwin.twin or the table builder's geometry.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np


def _rotation(axis, theta) -> np.ndarray:
    """(N, 3, 3) rotations by theta (N,) about the unit axis."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _shape_points(geometry) -> np.ndarray:
    """Points on and in one collision geometry (its frame): centre, corners, face centres, rims."""
    if geometry.box is not None:
        h = 0.5 * np.asarray(geometry.box.size, dtype=float)
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * h
        faces = np.vstack([np.diag(h), -np.diag(h)])
        return np.vstack([np.zeros((1, 3)), corners, faces])
    if geometry.cylinder is not None:
        r, half = float(geometry.cylinder.radius), 0.5 * float(geometry.cylinder.length)
        phi = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
        rim = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros_like(phi)], axis=1)
        pts = [np.zeros((1, 3)), [[0, 0, half]], [[0, 0, -half]]] + [rim + [0, 0, z] for z in (-half, 0.0, half)]
        return np.vstack(pts)
    r = float(geometry.sphere.radius)
    return np.vstack([np.zeros((1, 3)), np.diag([r, r, r]), -np.diag([r, r, r])])


class IndependentArm:
    """The collision shapes of ``ps``'s URDF as point sets at any joint states."""

    def __init__(self, ps):
        import yourdfpy

        fd, path = tempfile.mkstemp(suffix=".urdf")
        with os.fdopen(fd, "w") as fh:
            fh.write(ps.urdf())
        try:
            self.urdf = yourdfpy.URDF.load(path, build_scene_graph=True, load_meshes=False,
                                           build_collision_scene_graph=False, load_collision_meshes=False)
        finally:
            os.unlink(path)
        robot = self.urdf.robot
        self.joint_index = {name: j for j, name in enumerate(ps.family.joint_names)}
        self.root = next(link.name for link in robot.links if link.name not in {j.child for j in robot.joints})
        self.joints = []          # in an order where every parent comes first
        placed = {self.root}
        pending = list(robot.joints)
        while pending:
            j = next(j for j in pending if j.parent in placed)
            pending.remove(j)
            placed.add(j.child)
            self.joints.append(j)
        local, owner, centre = [], [], []
        for link in robot.links:
            for col in link.collisions:
                pts = _shape_points(col.geometry)
                T = np.eye(4) if col.origin is None else np.asarray(col.origin, dtype=float)
                local.append(pts @ T[:3, :3].T + T[:3, 3])
                owner += [link.name] * len(pts)
                centre += [True] + [False] * (len(pts) - 1)
        self.local = np.vstack(local)
        self.owner = np.array(owner)
        self.centre = np.array(centre)
        self.moving = self.owner != self.root

    def frames(self, Q) -> dict[str, np.ndarray]:
        """Every link's frame (N, 4, 4) in the base frame at joint states Q (N, 3)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, len(self.joint_index))
        N = len(Q)
        out = {self.root: np.broadcast_to(np.eye(4), (N, 4, 4)).copy()}
        for j in self.joints:
            origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)
            motion = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
            if j.type in ("revolute", "continuous", "prismatic"):
                q = Q[:, self.joint_index[j.name]]
                axis = np.asarray(j.axis, dtype=float)
                if j.type == "prismatic":
                    motion[:, :3, 3] = q[:, None] * axis / np.linalg.norm(axis)
                else:
                    motion[:, :3, :3] = _rotation(axis, q)
            out[j.child] = out[j.parent] @ origin @ motion
        return out

    def points(self, Q) -> np.ndarray:
        """(N, K, 3) the shapes' points at Q (``owner`` (K,) names their links)."""
        F = self.frames(Q)
        pts = np.empty((len(next(iter(F.values()))), len(self.local), 3))
        for name in set(self.owner.tolist()):
            sel = self.owner == name
            T = F[name]
            pts[:, sel] = np.einsum("nij,kj->nki", T[:, :3, :3], self.local[sel]) + T[:, None, :3, 3]
        return pts

    def below(self, Q, z: float, tol: float = 2e-3) -> np.ndarray:
        """(N,) a moving link reaches more than ``tol`` below the plane z."""
        return np.asarray((self.points(Q)[:, self.moving, 2] < z - tol).any(axis=1))

    def above(self, Q, z: float, tol: float = 3e-3) -> np.ndarray:
        """(N,) every moving link stays more than ``tol`` above the plane z."""
        return np.asarray((self.points(Q)[:, self.moving, 2] > z + tol).all(axis=1))

    def deep_inside(self, Q, mesh, tol: float = 2e-3) -> np.ndarray:
        """(N,) a point of the arm (the base too) lies inside the closed trimesh ``mesh`` with the
        six points ``tol`` away along the axes inside as well (trimesh's ray test); the shapes'
        centres are tried first."""
        pts = self.points(Q)
        deep = np.zeros(len(pts), dtype=bool)
        for subset in (self.centre, ~self.centre):
            todo = np.flatnonzero(~deep)
            if len(todo) == 0:
                break
            flat = pts[todo][:, subset].reshape(-1, 3)
            deep[todo] = _deep(flat, mesh, tol).reshape(len(todo), -1).any(axis=1)
        return deep


def _deep(points, mesh, tol: float) -> np.ndarray:
    lo, hi = mesh.bounds
    rows = np.flatnonzero(np.all((points > lo + tol) & (points < hi - tol), axis=1))
    for off in np.vstack([np.zeros((1, 3)), tol * np.eye(3), -tol * np.eye(3)]):
        if len(rows) == 0:
            break
        rows = rows[mesh.contains(points[rows] + off)]
    out = np.zeros(len(points), dtype=bool)
    out[rows] = True
    return out


def dense_moves(table, grid, moves: int, samples: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``moves`` random moves the table calls free (not stays): (their (s, a) pairs (M, 2),
    joint states along each, ends included (M, samples, 3))."""
    S = grid.n_states
    ns = table.next_state
    own = np.arange(S)[:, None]
    free = ~table.motion_collides & (ns != own)
    s, a = np.nonzero(free)
    if len(s) > moves:
        pick = rng.choice(len(s), size=moves, replace=False)
        s, a = s[pick], a[pick]
    q0, q1 = grid.q(s), grid.q(ns[s, a])
    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    return np.stack([s, a], axis=1), q0[:, None, :] + t * (q1 - q0)[:, None, :]
