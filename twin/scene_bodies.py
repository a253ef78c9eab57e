"""A scene's obstacles as PyBullet bodies in any client (for checks that are not a family
:class:`~armtwin.twin.Twin`: any robot model's body, the voxel occupancy of the workspace).

The shapes are the twin's: boxes, spheres and implicit cylinders as primitives, meshes as
concave triangle meshes, the ground the half-space below the plane ``ground_z``
(:func:`ground_body`, the twin's own ground).
"""

from __future__ import annotations

import numpy as np

from armtwin.errors import ArmtwinError

from ._bullet import pb
from .scene import GROUND_NAME, Obstacle, Scene

#: the ground is a box whose top face is the table plane, this wide (half width, m) and deep:
#: everything below the plane within reach of any arm (scenes stay within 100 m) is solid
GROUND_HALF_WIDTH_M = 100.0
GROUND_DEPTH_M = 100.0
#: how the ground is drawn: a slab of this half width and thickness (m) under the plane
GROUND_DRAWN_HALF_M, GROUND_DRAWN_THICK_M = 1.5, 0.01


def ground_body(client: int, z: float, rgba=None) -> int:
    """The half-space below the table plane z in ``client``: a box :data:`GROUND_HALF_WIDTH_M`
    wide and about :data:`GROUND_DEPTH_M` deep under it, drawn (with ``rgba``) as a thin slab.
    Its centre is a float32 number (``pb.multiplyTransforms``, which the bounds engine reads
    poses with, rounds to float32), so its top face is the plane z exactly."""
    centre = float(np.float32(z - GROUND_DEPTH_M / 2))
    half = z - centre
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[GROUND_HALF_WIDTH_M, GROUND_HALF_WIDTH_M, half],
                                  physicsClientId=client)
    vis = -1
    if rgba is not None:
        t = GROUND_DRAWN_THICK_M / 2
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[GROUND_DRAWN_HALF_M, GROUND_DRAWN_HALF_M, t],
                                   visualFramePosition=[0.0, 0.0, half - t], rgbaColor=list(rgba),
                                   physicsClientId=client)
    if col < 0:
        raise ArmtwinError("PyBullet could not create the ground's collision shape")
    return pb.createMultiBody(0.0, col, vis, basePosition=(0.0, 0.0, centre), physicsClientId=client)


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
        out[GROUND_NAME] = ground_body(client, scene.ground_z)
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
