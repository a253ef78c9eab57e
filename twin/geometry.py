"""The arm's geometry as numbers: its collision primitives as numpy functions of the joint state
(:class:`ArmModel`: forward kinematics checked against PyBullet, boxes/cylinders/spheres and the
balls covering them), the links each joint moves, the scene's bodies (:func:`scene_bodies`),
PyBullet's collision margin (:func:`check_margins`) and the test for rotational structure
(joint 1 turning the whole arm about the vertical axis through the origin).

The table builder bounds distances with these before it asks PyBullet (see
:mod:`armtwin.twin.distance`, :mod:`armtwin.rl.prune`, :mod:`armtwin.rl.field`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtwin.errors import ArmtwinError

from ._bullet import pb
from .distance import Solids, solids
from .rounding import PROBE_ABOVE, PROBE_BELOW, PYBULLET_MARGIN, Prober, Solid, shape_margin
from .scene import GROUND_NAME


def moved_links(twin, j: int) -> list[int]:
    """Link indices moved by movable joint j (its child link and all descendants)."""
    child = twin.link_name[twin.movable[j]]
    out = []
    for name, idx in twin.link_index.items():
        n = name
        while n in twin.parent_of and n != child:
            n = twin.parent_of[n]
        if n == child:
            out.append(idx)
    return sorted(out)


def quat_to_R(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw quaternions -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)     # PyBullet's are unit to ~1e-8 only
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


#: PyBullet's collision margin on boxes and cylinders (m): it rounds their edges and corners with
#: this radius (the primitive shrunk by the margin, swept by a ball of it); spheres are exact
COLLISION_MARGIN = PYBULLET_MARGIN
_KINDS = {pb.GEOM_BOX: "box", pb.GEOM_CYLINDER: "cylinder", pb.GEOM_SPHERE: "sphere"}
#: m: the kinematic model's link positions agree with PyBullet's to this (checked on build)
POSE_TOL = 1e-6
def solid_half(kind: str, dims) -> np.ndarray:
    """PyBullet's shape dimensions -> half extents: box (a, b, c); cylinder (r, r, half length);
    sphere (r, r, r)."""
    if kind == "box":
        return 0.5 * np.asarray(dims[:3], dtype=float)
    if kind == "cylinder":
        return np.array([dims[1], dims[1], 0.5 * dims[0]], dtype=float)
    return np.full(3, float(dims[0]))


def _rotations(axis, theta) -> np.ndarray:
    """(N, 3, 3) rotations by ``theta`` (N,) about the unit ``axis`` (Rodrigues)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


class ArmModel:
    """The arm's collision primitives as numpy functions of the joint state.

    Forward kinematics is the product of exponentials of the three joints' screw axes, read from
    the twin at a reference state (joint axes come in the child link's inertial frame, pivots at
    the child's link frame), and checked against PyBullet's own link states. Every moving link's
    primitives are ``solids`` (boxes, cylinders, spheres; the held object is a sphere at the TCP)
    and are covered by balls (``ball_*``) for coarse bounds.
    """

    def __init__(self, twin, ref=None):
        self.ref = np.asarray(twin.params.home if ref is None else ref, dtype=float)
        saved = twin.q
        twin.set_q_unchecked(self.ref)
        try:
            self._screws(twin)
            self._solids(twin)
            self.check(twin, np.vstack([twin.params.lower, twin.params.upper,
                                        0.3 * twin.params.lower + 0.7 * twin.params.upper]))
        finally:
            if np.all(np.isfinite(saved)):
                twin.set_q_unchecked(saved)

    def _screws(self, twin) -> None:
        c, rid = twin.client, twin.robot_id
        child_of = {twin.link_name[ji]: j for j, ji in enumerate(twin.movable)}

        def joint_of(name: str) -> int:
            while name not in child_of:
                if name not in twin.parent_of:
                    return -1
                name = twin.parent_of[name]
            return child_of[name]

        self.joint_of = joint_of
        self.omega, self.point, self.revolute = np.zeros((3, 3)), np.zeros((3, 3)), []
        for j, ji in enumerate(twin.movable):
            info = pb.getJointInfo(rid, ji, physicsClientId=c)
            if info[2] not in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                raise ArmtwinError(f"joint {info[1].decode()} is neither revolute nor prismatic")
            if j and joint_of(twin.parent_of[twin.link_name[ji]]) != j - 1:
                raise ArmtwinError("the table builder expects a serial chain: joint "
                                   f"{info[1].decode()} does not follow joint {j}")
            st = pb.getLinkState(rid, ji, computeForwardKinematics=1, physicsClientId=c)
            u = quat_to_R(np.asarray(st[1])) @ np.asarray(info[13], dtype=float)
            self.omega[j] = u / np.linalg.norm(u)
            self.point[j] = st[4]
            self.revolute.append(info[2] == pb.JOINT_REVOLUTE)
        self.links = [i for i in sorted(twin.link_index.values()) if i >= 0]
        self.link_joint = np.array([joint_of(twin.link_name[i]) for i in self.links])
        states = [pb.getLinkState(rid, i, computeForwardKinematics=1, physicsClientId=c) for i in self.links]
        self.com_pos = np.array([s[0] for s in states], dtype=float)

    def _solids(self, twin) -> None:
        c, rid = twin.client, twin.robot_id
        kinds, pos, rot, half, link, joint, exact, margin = [], [], [], [], [], [], [], []
        with Prober(c) as prober:
            for i, j in zip(self.links, self.link_joint):
                st = pb.getLinkState(rid, i, computeForwardKinematics=1, physicsClientId=c)
                mine = []
                for e in pb.getCollisionShapeData(rid, i, physicsClientId=c):
                    if e[2] not in _KINDS:
                        raise ArmtwinError(f"link {twin.link_name[i]} has a mesh or capsule collision shape; the "
                                           "table builder expects primitives (boxes, cylinders, spheres)")
                    p, o = pb.multiplyTransforms(st[0], st[1], e[5], e[6])
                    kind = _KINDS[e[2]]
                    mine.append(Solid.of(kind, p, quat_to_R(np.asarray(o)), solid_half(kind, e[3]), COLLISION_MARGIN))
                for m in prober.fit(mine, rid, i, f"link {twin.link_name[i]}"):
                    kinds.append(m.kind)
                    pos.append(m.pos)
                    rot.append(m.R)
                    half.append(m.half)
                    exact.append(m.exact)
                    margin.append(m.margin)
                    link.append(i)
                    joint.append(j)
            base_pos, base_orn = pb.getBasePositionAndOrientation(rid, physicsClientId=c)
            mine = []
            for e in pb.getCollisionShapeData(rid, -1, physicsClientId=c):
                if e[2] not in _KINDS:
                    raise ArmtwinError("the base link has a mesh or capsule collision shape; the table builder "
                                       "expects primitives (boxes, cylinders, spheres)")
                p, o = pb.multiplyTransforms(base_pos, base_orn, e[5], e[6])
                kind = _KINDS[e[2]]
                mine.append(Solid.of(kind, p, quat_to_R(np.asarray(o)), solid_half(kind, e[3]), COLLISION_MARGIN))
            fitted = prober.fit(mine, rid, -1, "the base link")
        #: the fixed base link's solids, one Solids each, and whether each is PyBullet's own shape
        self.base = [solids(m.kind, m.pos, m.R, m.half, m.margin) for m in fitted]
        self.base_exact = [m.exact for m in fitted]
        if twin.held_radius is not None:
            st = pb.getLinkState(rid, twin.tcp_index, computeForwardKinematics=1, physicsClientId=c)
            kinds.append("sphere")
            pos.append(st[4])
            rot.append(np.eye(3))
            half.append(np.full(3, twin.held_radius))
            exact.append(True)
            margin.append(0.0)
            link.append(twin.tcp_index)
            joint.append(self.joint_of("tcp"))
        self.kinds = kinds
        self.held = twin.held_radius is not None      # the last solid is the held object
        self.solid_pos, self.solid_rot = np.array(pos, dtype=float).reshape(-1, 3), np.array(rot).reshape(-1, 3, 3)
        self.solid_half, self.solid_link = np.array(half).reshape(-1, 3), np.array(link, dtype=int)
        #: (K,) bool: the solid's model is PyBullet's own shape (else it only bounds it from below:
        #: :func:`pybullet_half`), so its upper bounds hold
        self.solid_exact = np.array(exact, dtype=bool)
        #: (K,) the collision margin each solid is rounded by (:func:`~armtwin.twin.rounding.shape_margin`)
        self.solid_margin = np.array(margin, dtype=float)
        self.solid_joint = np.array(joint, dtype=int)
        self.ball_pos, self.ball_radii, self.ball_solid = self._balls(cover_balls)
        self.ball_link = self.solid_link[self.ball_solid]
        self.ball_joint = self.solid_joint[self.ball_solid]
        # a finer cover for the prunes (the coarse one bounds the motions' displacements)
        self.fine_pos, self.fine_radii, self.fine_solid = self._balls(fine_balls)
        self.fine_joint = self.solid_joint[self.fine_solid]

    def _balls(self, cover):
        centres, radii, owner = [], [], []
        for k, kind in enumerate(self.kinds):
            ctr, rad = cover(kind, self.solid_half[k])
            centres.append(self.solid_pos[k] + np.einsum("ij,nj->ni", self.solid_rot[k], ctr))
            radii.append(rad)
            owner.append(np.full(len(rad), k))
        if not owner:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=int)
        return np.concatenate(centres), np.concatenate(radii), np.concatenate(owner)

    # ------------------------------------------------------------------ kinematics
    def motions(self, Q) -> list[tuple[np.ndarray, np.ndarray]]:
        """For each joint j, the rigid motion (R (N, 3, 3), t (N, 3)) of everything it moves:
        x -> R x + t, joints 1..j composed, relative to the reference state (the last array
        asked about is remembered: the fill asks several questions about the same states)."""
        memo = getattr(self, "_memo", None)
        if memo is not None and memo[0] is Q and np.array_equal(memo[1], Q):
            return memo[2]
        out = self._motions(Q)
        self._memo = (Q, np.array(Q, copy=True), out)
        return out

    def _motions(self, Q) -> list[tuple[np.ndarray, np.ndarray]]:
        Q = np.asarray(Q, dtype=float).reshape(-1, 3)
        out, R, t = [], np.broadcast_to(np.eye(3), (len(Q), 3, 3)), np.zeros((len(Q), 3))
        for j in range(3):
            d = Q[:, j] - self.ref[j]
            if self.revolute[j]:
                Rj = _rotations(self.omega[j], d)
                tj = self.point[j] - np.einsum("nij,j->ni", Rj, self.point[j])
            else:
                Rj, tj = np.broadcast_to(np.eye(3), (len(Q), 3, 3)), d[:, None] * self.omega[j]
            t = t + np.einsum("nij,nj->ni", R, tj)
            R = np.matmul(R, Rj)
            out.append((R, t))
        return out

    def place(self, Q, points, joints) -> np.ndarray:
        """Points fixed to the links (their reference positions (K, 3), moving with ``joints``
        (K,)) at joint states Q: (N, K, 3)."""
        G = self.motions(Q)
        out = np.broadcast_to(points, (len(G[0][1]),) + points.shape).copy()
        for j in range(3):
            sel = joints == j
            if sel.any():
                R, t = G[j]
                out[:, sel] = np.matmul(points[sel][None], R.transpose(0, 2, 1)) + t[:, None, :]
        return out

    def ball_centers(self, Q) -> np.ndarray:
        return self.place(Q, self.ball_pos, self.ball_joint)

    def fine_centers(self, Q) -> np.ndarray:
        return self.place(Q, self.fine_pos, self.fine_joint)

    def solid_poses(self, Q) -> tuple[np.ndarray, np.ndarray]:
        """Centres (N, K, 3) and orientations (N, K, 3, 3) of the solids at Q."""
        G = self.motions(Q)
        N = len(G[0][1])
        pos = np.broadcast_to(self.solid_pos, (N,) + self.solid_pos.shape).copy()
        rot = np.broadcast_to(self.solid_rot, (N,) + self.solid_rot.shape).copy()
        for j in range(3):
            sel = self.solid_joint == j
            if sel.any():
                R, t = G[j]
                pos[:, sel] = np.matmul(self.solid_pos[sel][None], R.transpose(0, 2, 1)) + t[:, None, :]
                rot[:, sel] = np.matmul(R[:, None], self.solid_rot[sel][None])
        return pos, rot

    def axis_distances(self, Q, joints=(0, 1, 2)) -> np.ndarray:
        """(N, 3, B): each ball centre's distance from each joint's axis at Q (inf where the joint
        does not move the ball or is not among ``joints``, 0 for a prismatic joint). Joint j's
        distances depend only on the joints after it (the chain is serial)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, 3)
        G = self.motions(Q)
        centres = self.ball_centers(Q)
        out = np.full((len(Q), 3, len(self.ball_radii)), np.inf)
        for j in joints:
            sel = self.ball_joint >= j
            if not self.revolute[j]:
                out[:, j, sel] = 0.0
                continue
            R, t = (np.broadcast_to(np.eye(3), (len(Q), 3, 3)), np.zeros((len(Q), 3))) if j == 0 else G[j - 1]
            u = np.einsum("nij,j->ni", R, self.omega[j])
            p = np.einsum("nij,j->ni", R, self.point[j]) + t
            v = centres[:, sel] - p[:, None, :]
            along = np.einsum("nki,ni->nk", v, u)
            w = v - along[..., None] * u[:, None, :]
            out[:, j, sel] = np.sqrt(np.einsum("nki,nki->nk", w, w))
        return out

    def check(self, twin, Q, tol: float = POSE_TOL) -> None:
        """Raise ArmtwinError unless the model's link positions match PyBullet's at Q."""
        c, rid = twin.client, twin.robot_id
        model = self.place(Q, self.com_pos, self.link_joint)
        for n, q in enumerate(np.asarray(Q, dtype=float)):
            twin.set_q_unchecked(q)
            got = np.array([pb.getLinkState(rid, i, computeForwardKinematics=1, physicsClientId=c)[0]
                            for i in self.links])
            err = float(np.abs(got - model[n]).max())
            if err > tol:
                raise ArmtwinError(f"the arm's kinematic model differs from PyBullet by {err:.3g} m at "
                                   f"q = {q.round(4).tolist()}; expected a serial chain of revolute/prismatic joints")


def cover_balls(kind: str, half) -> tuple[np.ndarray, np.ndarray]:
    """Balls covering one solid in its own frame: (centres (n, 3), radii (n,))."""
    if kind == "cylinder":
        r, h = float(half[0]), 2.0 * float(half[2])
        n = max(1, int(np.ceil(h / max(r, 1e-3))))
        s = h / n
        zs = -h / 2 + s * (np.arange(n) + 0.5)
        return np.stack([np.zeros(n), np.zeros(n), zs], axis=1), np.full(n, np.hypot(r, s / 2))
    if kind == "sphere":
        return np.zeros((1, 3)), np.array([float(half[0])])
    return np.zeros((1, 3)), np.array([float(np.linalg.norm(half))])


def fine_balls(kind: str, half) -> tuple[np.ndarray, np.ndarray]:
    """A finer cover for the prunes: a box split into near-cubes of half its smallest half
    extent (a ball each; one ball about a cube reaches 73 % beyond its faces); cylinders and
    spheres as :func:`cover_balls` has them."""
    if kind != "box":
        return cover_balls(kind, half)
    half = np.asarray(half, dtype=float)
    n = np.maximum(1, np.ceil(half / max(half.min(), 1e-3))).astype(int) * 2
    n = np.minimum(n, 8)
    sub = half / n
    axes = [-half[k] + sub[k] * (2 * np.arange(n[k]) + 1) for k in range(3)]
    ctr = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return ctr, np.full(len(ctr), float(np.linalg.norm(sub)))


def arm_balls(twin, Q) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Balls covering every moving link's collision shapes at joint states Q (N, 3).

    Returns ``centers`` (N, K, 3), ``radii`` (K,), ``link`` (K,) link indices, and ``axis_dist``
    (N, 3, K): the distance of each ball centre from each movable joint's axis (inf where the
    joint does not move the ball, 0 for a prismatic joint: the step itself bounds the motion).
    Computed by :class:`ArmModel` (numpy forward kinematics, cross-checked against PyBullet).
    """
    model = ArmModel(twin)
    Q = np.asarray(Q, dtype=float).reshape(-1, 3)
    return model.ball_centers(Q), model.ball_radii, model.ball_link, model.axis_distances(Q)


def rotational_structure(twin) -> bool:
    """True when joint 1 turns every link but the base about the vertical axis through the
    origin, the base consists of z-axis cylinders / spheres on that axis, and the arm stays well
    inside the ground slab: then self and ground contacts do not depend on joint 1."""
    c, rid = twin.client, twin.robot_id
    j1 = twin.movable[0]
    info = pb.getJointInfo(rid, j1, physicsClientId=c)
    if info[2] != pb.JOINT_REVOLUTE or twin.parent_of[twin.link_name[j1]] != twin.link_name[-1]:
        return False
    if set(moved_links(twin, 0)) != {i for i in twin.link_index.values() if i >= 0}:
        return False
    twin.set_q(twin.params.home)
    st = pb.getLinkState(rid, j1, computeForwardKinematics=1, physicsClientId=c)
    R = np.array(pb.getMatrixFromQuaternion(st[1])).reshape(3, 3)   # the axis is given in the inertial frame
    axis = R @ np.asarray(info[13], dtype=float)
    if abs(abs(axis[2]) - 1.0) > 1e-9 or np.hypot(st[4][0], st[4][1]) > 1e-9:
        return False
    base_pos, base_orn = pb.getBasePositionAndOrientation(rid, physicsClientId=c)   # inertial frame
    for e in pb.getCollisionShapeData(rid, -1, physicsClientId=c):
        kind, lpos, lorn = e[2], e[5], e[6]
        if kind not in (pb.GEOM_CYLINDER, pb.GEOM_SPHERE, pb.GEOM_CAPSULE):
            return False
        pos, orn = pb.multiplyTransforms(base_pos, base_orn, lpos, lorn)
        if np.hypot(pos[0], pos[1]) > 1e-9:
            return False
        if kind != pb.GEOM_SPHERE and np.abs(np.asarray(orn[:3])).max() > 1e-9:
            return False   # a tilted cylinder is not symmetric about z
    return True


def rotate_z(centers, angles):
    """Ball centres (P, K, 3) turned about z by ``angles`` (P,)."""
    ca, sa = np.cos(angles)[:, None], np.sin(angles)[:, None]
    out = centers.copy()
    out[..., 0] = ca * centers[..., 0] - sa * centers[..., 1]
    out[..., 1] = sa * centers[..., 0] + ca * centers[..., 1]
    return out


def rotate_z_frames(R, angles):
    """Orientations (P, K, 3, 3) turned about z by ``angles`` (P,)."""
    ca, sa = np.cos(angles)[:, None, None], np.sin(angles)[:, None, None]
    out = R.copy()
    out[..., 0, :] = ca * R[..., 0, :] - sa * R[..., 1, :]
    out[..., 1, :] = sa * R[..., 0, :] + ca * R[..., 1, :]
    return out


@dataclass(frozen=True)
class Body:
    """One scene body as numbers: its PyBullet id, its solid (None for a mesh), its axis-aligned
    box, the fixed base link's distance to it (inf where the pair is not checked) and whether the
    solid is PyBullet's own shape (``exact``: its upper bounds hold) or only contains it."""

    name: str
    body_id: int
    solid: Solids | None
    aabb: tuple[np.ndarray, np.ndarray]
    base_distance: float
    exact: bool = True


def scene_bodies(twin, ground: bool = False, reach: float = 1.0) -> list[Body]:
    """The scene's bodies (the ground plane too with ``ground``) in ``twin.obstacle_ids`` order."""
    c, rid = twin.client, twin.robot_id
    out = []
    with Prober(c) as prober:
        for name, bid in twin.obstacle_ids.items():
            if name == GROUND_NAME and not ground:
                continue
            e = pb.getCollisionShapeData(bid, -1, physicsClientId=c)[0]
            solid, exact = None, False
            if e[2] in _KINDS:
                pos, orn = pb.getBasePositionAndOrientation(bid, physicsClientId=c)
                p, o = pb.multiplyTransforms(pos, orn, e[5], e[6])
                kind = _KINDS[e[2]]
                m = prober.fit([Solid.of(kind, p, quat_to_R(np.asarray(o)), solid_half(kind, e[3]), COLLISION_MARGIN)],
                               bid, -1, f"obstacle {name!r}")[0]
                solid, exact = solids(kind, m.pos, m.R, m.half, m.margin), m.exact
            lo, hi = pb.getAABB(bid, -1, physicsClientId=c)
            if tuple(sorted(("base_link", name))) in twin.allowed_pairs:
                base = np.inf
            else:
                pts = pb.getClosestPoints(rid, bid, reach, -1, -1, physicsClientId=c)
                base = min((pt[8] for pt in pts), default=reach)
                # PyBullet measures to a solid mesh's surface only: a base inside it is that deep at least
                base = min([base] + [-r for r, solid in twin.interior.base_in if solid == name])
            out.append(Body(name, bid, solid, (np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)), float(base),
                            exact))
    return out


def check_margins(twin, model: ArmModel, bodies: list[Body], tol: float = PROBE_BELOW) -> None:
    """Confirm the solids' models against PyBullet at probes around every box and cylinder of
    the arm and the scene (the distance bounds rest on them): PyBullet's distance never falls
    more than ``tol`` below a model, nor rises above an exact one by more than
    :data:`~armtwin.twin.rounding.PROBE_ABOVE`. Raises ArmtwinError otherwise. The models are
    fitted to the probes when they are built (:class:`ArmModel`, :func:`scene_bodies`), so this
    fails only where the collision margin they assume (:data:`COLLISION_MARGIN`) is not PyBullet's."""
    c, rid = twin.client, twin.robot_id
    saved = twin.q
    twin.set_q_unchecked(model.ref)
    try:
        def solid(kind, pos, R, half, exact, margin):
            # the margin the rule gives with this module's margin (a wrong assumption shows here)
            m = margin if margin < PYBULLET_MARGIN else shape_margin(kind, half, COLLISION_MARGIN)
            return Solid(kind, pos, R, half, exact, m)

        groups = []
        K = len(model.kinds) - (1 if model.held else 0)
        for i in sorted({int(v) for v in model.solid_link[:K]}):
            groups.append(([solid(model.kinds[k], model.solid_pos[k], model.solid_rot[k], model.solid_half[k],
                                  bool(model.solid_exact[k]), float(model.solid_margin[k]))
                            for k in range(K) if int(model.solid_link[k]) == i], rid, i))
        groups.append(([solid(B.kind, B.c[0], B.R[0], B.half[0], ex, B.margin) for B, ex in zip(model.base, model.base_exact)],
                       rid, -1))
        groups += [([solid(b.solid.kind, b.solid.c[0], b.solid.R[0], b.solid.half[0], b.exact, b.solid.margin)], b.body_id, -1)
                   for b in bodies if b.solid is not None]
        with Prober(c) as prober:
            for shapes, body, link in groups:
                for m in shapes:
                    if m.kind == "sphere":
                        continue
                    got, want = prober.compare(shapes, m, body, link)
                    if float(np.max(want - got)) > tol or (m.exact and float(np.max(got - want)) > PROBE_ABOVE):
                        k = int(np.argmax(np.abs(got - want)))
                        raise ArmtwinError(f"PyBullet rounds a {m.kind}'s corners differently from the "
                                           f"{COLLISION_MARGIN} m collision margin the table builder assumes "
                                           f"({got[k]:.6f} m from a probe; expected {want[k]:.6f} m)")
    finally:
        if np.all(np.isfinite(saved)):
            twin.set_q_unchecked(saved)
