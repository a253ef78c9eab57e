"""What a twin of any URDF needs besides PyBullet's loader: the link pairs that touch at every
pose (an SRDF's ``disable_collisions``, found by sampling), and the base pose that makes the
chain's base link the world frame."""

from __future__ import annotations

import numpy as np

from ._bullet import pb
from .scene import GROUND_NAME

__all__ = ["TOUCH_SAMPLES", "base_pose", "touching_pairs"]

#: random joint states (and home) a URDF robot's link pairs are sampled at: a pair in contact at
#: every one of them touches by construction and is excluded (``Twin.touching_pairs``)
TOUCH_SAMPLES = 64


def touching_pairs(twin, samples: int = TOUCH_SAMPLES, seed: int = 0) -> tuple[tuple[str, str], ...]:
    """Link pairs (and link-ground pairs) of ``twin`` in contact at home and at ``samples``
    random states inside the limits: they touch by construction (real meshes often overlap their
    grandparent at every pose), so checking them would make every state collide. Called before
    the twin's collision filters are set; leaves the twin's state unset."""
    from .contact import confirmed

    ps = twin.params
    rng = np.random.default_rng(seed)
    Q = np.vstack([ps.home, rng.uniform(ps.lower, ps.upper, size=(samples, twin.model.nq))])
    c, rid = twin.client, twin.robot_id
    ground = twin.obstacle_ids.get(GROUND_NAME)
    common: set[tuple[str, str]] | None = None
    for q in Q:
        twin.set_q_unchecked(q)
        pb.performCollisionDetection(physicsClientId=c)
        found = set()
        for pt in pb.getContactPoints(bodyA=rid, physicsClientId=c):
            if (pt[2] == rid or pt[2] == ground) and confirmed(pt, c):
                a = twin.link_name[pt[3]]
                b = twin.link_name[pt[4]] if pt[2] == rid else GROUND_NAME
                found.add((min(a, b), max(a, b)))
        common = found if common is None else common & found
        if not common:
            break
    twin.set_q_unchecked(ps.home)
    return tuple(sorted(common or ()))


def base_pose(T: np.ndarray) -> tuple[list[float], list[float]]:
    """A 4x4 transform as PyBullet's (position, xyzw quaternion)."""
    R = T[:3, :3]
    w = 0.5 * np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2]))
    x = 0.5 * np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2]))
    y = 0.5 * np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2]))
    z = 0.5 * np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2]))
    x = float(np.copysign(x, R[2, 1] - R[1, 2]))
    y = float(np.copysign(y, R[0, 2] - R[2, 0]))
    z = float(np.copysign(z, R[1, 0] - R[0, 1]))
    return [float(v) for v in T[:3, 3]], [x, y, z, float(w)]
