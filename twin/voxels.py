"""A voxel occupancy grid of a scene: which voxels of a workspace box the obstacles and the
ground block (for the lattice search's breadth-first workspace heuristic,
:class:`armtwin.rl.lattice_heuristics.VoxelField`).

Each obstacle is a PyBullet body; a probe sphere at a voxel's centre reads the obstacle's signed
distance there (PyBullet's closest points: negative inside a primitive, the depth). With
``conservative=True`` (the default) a voxel is occupied only when it lies wholly inside an
obstacle — its centre deeper than the voxel's half-diagonal — so a free TCP never sits in an
occupied voxel and the heuristic stays a lower bound. With ``conservative=False`` a voxel is
occupied when an obstacle may touch it (its centre within the half-diagonal: SBPL's inflated
grid, a better guide that is no longer a bound). A concave mesh has no inside for PyBullet: its
inside is trimesh's (``contains``, a watertight mesh), its depth PyBullet's distance to the
surface. The ground blocks the voxels wholly below it (conservative) or reaching below it. Only
the voxels near an obstacle's bounding box are probed.
"""

from __future__ import annotations

import numpy as np

from armtwin.errors import ArmtwinError

from ._bullet import pb
from .scene import Scene
from .scene_bodies import add_scene_bodies, body_aabb, remove_bodies

#: m: radius of the probe sphere (added back to every distance)
PROBE_RADIUS = 1e-5
#: m: PyBullet's distances may be this far off its exact shapes (the collision margin)
SHAPE_SLACK_M = 1e-3
#: the largest grid this builder makes
MAX_VOXELS = 8_000_000


def grid_shape(lo, hi, resolution: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """(origin (3,), shape): the voxel grid of side ``resolution`` (m) that covers ``lo .. hi``."""
    lo, hi = np.asarray(lo, dtype=float).reshape(3), np.asarray(hi, dtype=float).reshape(3)
    r = float(resolution)
    if not (r > 0 and np.isfinite(r)) or not np.all(hi > lo):
        raise ArmtwinError(f"a voxel grid needs a resolution > 0 m and lo < hi; got {resolution}, {lo.tolist()}, "
                           f"{hi.tolist()}")
    n = np.maximum(np.ceil((hi - lo) / r - 1e-9).astype(int), 1)
    if int(np.prod(n)) > MAX_VOXELS:
        raise ArmtwinError(f"a voxel grid of {' x '.join(map(str, n))} voxels is too large (at most {MAX_VOXELS:,}); "
                           "expected a coarser resolution")
    return lo, (int(n[0]), int(n[1]), int(n[2]))


def scene_occupancy(scene: Scene, lo, hi, resolution: float, *, client: int | None = None,
                    conservative: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(occupied (X, Y, Z) bool, origin (3,))`` for the box ``lo .. hi`` (m, base frame) at
    ``resolution`` (see the module docstring). ``client``: a PyBullet client to build the
    obstacles in (they are removed afterwards); None: a private DIRECT client."""
    origin, shape = grid_shape(lo, hi, resolution)
    r = float(resolution)
    occ = np.zeros(shape, dtype=bool)
    zc = origin[2] + (np.arange(shape[2]) + 0.5) * r
    if scene.ground_z is not None:
        below = (zc + r / 2 <= scene.ground_z) if conservative else (zc - r / 2 < scene.ground_z)
        occ[:, :, below] = True
    if not scene.obstacles:
        return occ, origin
    own = client is None
    cid = int(pb.connect(pb.DIRECT)) if own else int(client)
    if cid < 0:
        raise ArmtwinError("cannot start a PyBullet DIRECT client")
    try:
        bodies = add_scene_bodies(scene, cid, ground=False)
        try:
            _probe_obstacles(scene, bodies, occ, origin, r, cid, conservative)
        finally:
            remove_bodies(bodies, cid)
    finally:
        if own:
            pb.disconnect(physicsClientId=cid)
    return occ, origin


def _probe_obstacles(scene: Scene, bodies: dict[str, int], occ: np.ndarray, origin: np.ndarray, r: float,
                     cid: int, conservative: bool) -> None:
    half_diag = 0.5 * np.sqrt(3.0) * r
    reach = half_diag + SHAPE_SLACK_M
    shape = np.array(occ.shape)
    probe = pb.createMultiBody(0.0, pb.createCollisionShape(pb.GEOM_SPHERE, radius=PROBE_RADIUS, physicsClientId=cid),
                               -1, [0.0, 0.0, 0.0], physicsClientId=cid)
    try:
        for ob in scene.obstacles:
            bid = bodies[ob.name]
            box = body_aabb(bid, cid)
            i0 = np.clip(np.floor((box[0] - reach - origin) / r).astype(int), 0, shape)
            i1 = np.clip(np.ceil((box[1] + reach - origin) / r).astype(int), 0, shape)
            if np.any(i1 <= i0):
                continue
            axes = [origin[a] + (np.arange(i0[a], i1[a]) + 0.5) * r for a in range(3)]  # xyz
            C = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            d = _distances(probe, bid, C, reach + 0.01, cid)
            if ob.shape == "mesh":
                inside = _mesh_contains(ob, C)
                hit = inside & (d >= reach) if conservative else inside | (d <= half_diag)
            else:
                hit = d <= -reach if conservative else d <= half_diag
            sub = occ[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]]
            sub |= hit.reshape(sub.shape)
    finally:
        pb.removeBody(probe, physicsClientId=cid)


def _distances(probe: int, body: int, C: np.ndarray, cap: float, cid: int) -> np.ndarray:
    out = np.empty(len(C))
    for i, c in enumerate(C.tolist()):
        pb.resetBasePositionAndOrientation(probe, c, (0.0, 0.0, 0.0, 1.0), physicsClientId=cid)
        pts = pb.getClosestPoints(probe, body, cap, physicsClientId=cid)
        out[i] = min((p[8] for p in pts), default=cap) + PROBE_RADIUS
    return out


def _mesh_contains(ob, C: np.ndarray) -> np.ndarray:
    """Which points (base frame) lie inside the mesh obstacle ``ob`` (trimesh; False for a mesh
    that is not watertight: no inside, so nothing is blocked — still conservative)."""
    import trimesh

    verts, faces = ob.load_mesh()
    mesh = trimesh.Trimesh(verts, faces, process=True)      # merged vertices: an STL's faces share none
    if not mesh.is_watertight:
        return np.zeros(len(C), dtype=bool)
    R = np.array(pb.getMatrixFromQuaternion(pb.getQuaternionFromEuler(ob.rpy))).reshape(3, 3)
    local = (C - np.asarray(ob.position)) @ R
    return np.asarray(mesh.contains(local), dtype=bool)
