"""A scene's obstacles as PyBullet bodies in any client (for checks that are not a family
:class:`~armtwin.twin.Twin`: any robot model's body, the voxel occupancy of the workspace).

The shapes are the twin's: boxes, spheres and implicit cylinders as primitives, meshes as
concave triangle meshes, the ground a 3 m x 3 m slab whose top face is the plane ``ground_z``.
"""

from __future__ import annotations

import numpy as np

from armtwin.errors import ArmtwinError

from ._bullet import pb
from .scene import GROUND_NAME, Obstacle, Scene

#: m: half the side of the ground slab, and its thickness
GROUND_HALF_M = 1.5
GROUND_THICKNESS_M = 0.01


def obstacle_shape(ob: Obstacle, client: int) -> int:
    """A collision shape id for ``ob`` in ``client``."""
    if ob.shape == "box":
        size = ob.size if ob.size is not None else (0.0, 0.0, 0.0)
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[s / 2 for s in size], physicsClientId=client)
    elif ob.shape == "sphere":
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=ob.radius, physicsClientId=client)
    elif ob.shape == "cylinder":
        shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=ob.radius, height=ob.length, physicsClientId=client)
    else:
        verts, faces = ob.load_mesh()
        shape = pb.createCollisionShape(pb.GEOM_MESH, vertices=verts.tolist(), indices=faces.reshape(-1).tolist(),
                                        flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=client)
    if shape < 0:
        raise ArmtwinError(f"PyBullet could not create the collision shape of obstacle {ob.name!r}")
    return shape


def add_scene_bodies(scene: Scene, client: int, *, ground: bool = True) -> dict[str, int]:
    """Static bodies for every obstacle of ``scene`` (and the ground, if the scene has one and
    ``ground``) in ``client``: name -> body id."""
    out: dict[str, int] = {}
    if ground and scene.ground_z is not None:
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[GROUND_HALF_M, GROUND_HALF_M, GROUND_THICKNESS_M / 2],
                                        physicsClientId=client)
        out[GROUND_NAME] = pb.createMultiBody(0.0, shape, -1, [0.0, 0.0, scene.ground_z - GROUND_THICKNESS_M / 2],
                                              physicsClientId=client)
    for ob in scene.obstacles:
        orn = pb.getQuaternionFromEuler(ob.rpy)
        out[ob.name] = pb.createMultiBody(0.0, obstacle_shape(ob, client), -1, list(ob.position), orn,
                                          physicsClientId=client)
    return out


def body_aabb(body: int, client: int) -> np.ndarray:
    """(2, 3): PyBullet's axis-aligned box of a body's base (with its collision margin)."""
    return np.array(pb.getAABB(body, -1, physicsClientId=client), dtype=float)


def remove_bodies(bodies: dict[str, int], client: int) -> None:
    for bid in bodies.values():
        pb.removeBody(bid, physicsClientId=client)
