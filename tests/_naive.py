"""A naive PyBullet collision loop written here, independent of armtwin's twin: load the URDF,
place box/sphere/cylinder obstacles, and at every joint state ask ``getClosestPoints`` for every
link pair and link-obstacle pair that is not excluded. The reference the twin's verdicts and the
table fills are tested against, state by state."""

from __future__ import annotations

import itertools
import os
import tempfile

import numpy as np
import pybullet as p

#: m: deeper than this is a collision (the twin's CONTACT_TOLERANCE)
DEPTH = 1e-6


class NaiveChecker:
    """``urdf_text`` loaded in its own DIRECT client, the chain joints ``joint_names`` set by
    name, ``held`` joints at their values, obstacles from a Scene (boxes, spheres, cylinders and
    the ground), pairs in ``excluded`` (names, either order) never checked."""

    def __init__(self, urdf_text: str, joint_names, *, held=None, scene=None, excluded=(), base_pose=None):
        self.cid = p.connect(p.DIRECT)
        fd, path = tempfile.mkstemp(suffix=".urdf")
        with os.fdopen(fd, "w") as fh:
            fh.write(urdf_text)
        pos, orn = base_pose or ((0, 0, 0), (0, 0, 0, 1))
        try:
            self.body = p.loadURDF(path, pos, orn, useFixedBase=True, physicsClientId=self.cid,
                                   flags=p.URDF_USE_IMPLICIT_CYLINDER)
        finally:
            os.unlink(path)
        c = self.cid
        self.links = {p.getBodyInfo(self.body, physicsClientId=c)[0].decode(): -1}
        joints = {}
        for i in range(p.getNumJoints(self.body, physicsClientId=c)):
            info = p.getJointInfo(self.body, i, physicsClientId=c)
            joints[info[1].decode()] = i
            self.links[info[12].decode()] = i
        self.chain = [joints[n] for n in joint_names]
        for name, value in (held or {}).items():
            p.resetJointState(self.body, joints[name], value, physicsClientId=c)
        self.obstacles = {}
        if scene is not None:
            if scene.ground_z is not None:      # the half-space below the table plane (100 m wide and deep)
                z = float(scene.ground_z)
                self.obstacles["ground"] = self._box((100.0, 100.0, 50.0), (0, 0, z - 50.0), (0, 0, 0))
            for ob in scene.obstacles:
                if ob.shape == "box":
                    self.obstacles[ob.name] = self._box(tuple(s / 2 for s in ob.size), ob.position, ob.rpy)
                elif ob.shape == "sphere":
                    col = p.createCollisionShape(p.GEOM_SPHERE, radius=ob.radius, physicsClientId=c)
                    self.obstacles[ob.name] = self._body(col, ob.position, ob.rpy)
                elif ob.shape == "cylinder":
                    col = p.createCollisionShape(p.GEOM_CYLINDER, radius=ob.radius, height=ob.length,
                                                 physicsClientId=c)
                    self.obstacles[ob.name] = self._body(col, ob.position, ob.rpy)
                else:
                    raise ValueError(f"the naive loop knows no {ob.shape} obstacles")
        skip = {frozenset(pair) for pair in excluded}
        names = list(self.links)
        self.self_pairs = [(a, b) for a, b in itertools.combinations(names, 2) if frozenset((a, b)) not in skip]
        self.obstacle_pairs = [(a, o) for a in names for o in self.obstacles if frozenset((a, o)) not in skip]

    def _box(self, half, pos, rpy):
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.cid)
        return self._body(col, pos, rpy)

    def _body(self, col, pos, rpy):
        return p.createMultiBody(0, col, -1, basePosition=pos, baseOrientation=p.getQuaternionFromEuler(rpy),
                                 physicsClientId=self.cid)

    def collides(self, q) -> bool:
        c, b = self.cid, self.body
        for idx, v in zip(self.chain, q):
            p.resetJointState(b, idx, float(v), physicsClientId=c)
        for la, lb in self.self_pairs:
            pts = p.getClosestPoints(b, b, 0.0, self.links[la], self.links[lb], physicsClientId=c)
            if any(pt[8] < -DEPTH for pt in pts):
                return True
        for la, name in self.obstacle_pairs:
            pts = p.getClosestPoints(b, self.obstacles[name], 0.0, self.links[la], -1, physicsClientId=c)
            if any(pt[8] < -DEPTH for pt in pts):
                return True
        return False

    def verdicts(self, Q) -> np.ndarray:
        return np.array([self.collides(q) for q in np.asarray(Q, dtype=float)], dtype=bool)

    def close(self) -> None:
        p.disconnect(physicsClientId=self.cid)


def naive_for(twin, **kw) -> NaiveChecker:
    """The naive loop over the same URDF text, held joints, base pose, scene and excluded pairs as ``twin``."""
    m = twin.model
    pos, orn = p.getBasePositionAndOrientation(twin.robot_id, physicsClientId=twin.client)
    # the twin's base pose is its link frame only where the root's inertial frame is at its origin:
    # ask PyBullet for the root's link frame through the dynamics info instead
    info = p.getDynamicsInfo(twin.robot_id, -1, physicsClientId=twin.client)
    inv_pos, inv_orn = p.invertTransform(info[3], info[4])
    frame = p.multiplyTransforms(pos, orn, inv_pos, inv_orn)
    held = {n: v + m.joint(n).offset for n, v in m.held.items()}
    return NaiveChecker(twin.urdf_text, m.joint_names, held=held, scene=twin.scene, excluded=twin.allowed_pairs,
                        base_pose=frame, **kw)
