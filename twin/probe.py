"""Point queries against a twin's scene: how far a point (a target, a pick or place point) is
from each obstacle and the ground, by PyBullet closest-point queries against a tiny probe sphere.
"""

from __future__ import annotations

import numpy as np

from ._bullet import pb

#: m: radius of the probe sphere (added back to every distance)
PROBE_RADIUS = 1e-5
#: m: how deep inside a solid mesh a point's depth is measured (scenes stay within 100 m)
MAX_DEPTH_M = 200.0


def point_distances(twin, xyz, max_distance: float = 1.0) -> dict[str, float]:
    """Signed distance (m) from the point ``xyz`` (base frame) to every obstacle of ``twin``'s
    scene, the ground included: negative inside (below the ground plane, inside a primitive or a
    closed mesh: minus the distance to its surface), 0 on the surface, ``max_distance`` at or
    beyond it. The arm and a held object are not obstacles."""
    c = twin.client
    shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=PROBE_RADIUS, physicsClientId=c)
    probe = pb.createMultiBody(0.0, shape, -1, basePosition=[float(v) for v in np.asarray(xyz, float)],
                               physicsClientId=c)
    try:
        out = {}
        for name, bid in twin.obstacle_ids.items():
            solid = twin.solids.get(name)
            inside = solid is not None and bool(solid.contains(np.asarray(xyz, dtype=float))[0])
            # PyBullet measures to a mesh's surface from either side: inside a solid, farther is deeper
            pts = pb.getClosestPoints(probe, bid, MAX_DEPTH_M if inside else max_distance, physicsClientId=c)
            d = min((pt[8] for pt in pts), default=MAX_DEPTH_M if inside else max_distance) + PROBE_RADIUS
            out[name] = -abs(d) if inside else float(min(d, max_distance))
        return out
    finally:
        pb.removeBody(probe, physicsClientId=c)
