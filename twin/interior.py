"""Which of the arm's collision shapes lie inside a scene's solid meshes.

PyBullet's queries see a mesh obstacle as its surface. For a closed mesh
(:mod:`armtwin.twin.solid`) the twin also asks whether the centre of any collision shape of the
arm (or of a held object; a point of the mesh for a mesh shape, :func:`shape_point`) lies inside
the solid: a shape with its point inside overlaps the solid by at least the largest ball about
that point inside the shape (its *inscribed radius*), and a shape partly inside with its point
outside crosses the surface, which PyBullet reports.
So surface contacts and this test together decide "does the arm overlap the solid".
"""

from __future__ import annotations

import numpy as np

from ._bullet import pb
from .geometry import quat_to_R


def inscribed_radius(geom: int, dims) -> float:
    """The radius of the largest ball about a collision shape's centre inside it (0 where the
    shape is neither a box, a sphere, a cylinder nor a capsule: a point, then)."""
    if geom == pb.GEOM_BOX:
        return 0.5 * float(min(dims[:3]))
    if geom == pb.GEOM_SPHERE:
        return float(dims[0])
    if geom == pb.GEOM_CYLINDER:
        return float(min(dims[1], 0.5 * dims[0]))
    if geom == pb.GEOM_CAPSULE:
        return float(dims[1])
    return 0.0


def shape_point(entry) -> np.ndarray:
    """The point of a collision shape (an entry of ``getCollisionShapeData``) the interior test
    takes, in the link's inertial frame: a primitive's centre; a mesh's first vertex (a mesh's own
    origin may lie anywhere, far from its geometry: a mesh wholly inside a solid has every vertex
    inside it). A mesh file that cannot be read again is an error, never a point off the mesh."""
    centre = np.asarray(entry[5], dtype=float)
    if entry[2] != pb.GEOM_MESH:
        return centre
    import trimesh

    from armtwin.errors import ArmtwinError

    name = entry[4].decode() if isinstance(entry[4], bytes) else str(entry[4])
    try:
        mesh = trimesh.load(name, force="mesh")
        vertex = np.asarray(mesh.vertices[0], dtype=float)     # type: ignore[union-attr]
    except Exception as exc:        # noqa: BLE001 - any reader failure is the same message
        raise ArmtwinError(f"collision mesh {name} cannot be read for the solid-interior test ({exc}); expected a "
                           "mesh file trimesh reads") from None
    R = quat_to_R(np.asarray(entry[6], dtype=float))
    return centre + R @ (vertex * np.asarray(entry[3], dtype=float))


class Interior:
    """The points of ``twin``'s arm tested against the solid meshes of its scene
    (``twin.solids``, name -> :class:`~armtwin.twin.solid.SolidMesh`): the centre of every
    collision shape (a link's shapes sit in its inertial frame) and, while one is held, the held
    object's. The fixed base's points are tested once, here."""

    def __init__(self, twin):
        self.twin = twin
        self.solids = dict(twin.solids)
        self.names: tuple[str, ...] = tuple(self.solids)
        c, rid = twin.client, twin.robot_id
        local, radius, link = [], [], []
        for li in sorted(twin.link_name):
            for e in pb.getCollisionShapeData(rid, li, physicsClientId=c):
                local.append(shape_point(e))
                radius.append(inscribed_radius(e[2], e[3]))
                link.append(li)
        link_arr = np.array(link, dtype=int)
        local_arr = np.array(local, dtype=float).reshape(-1, 3)
        radius_arr = np.array(radius, dtype=float)
        moving = link_arr >= 0
        #: links whose frames a state needs (the TCP last: a held object sits there)
        self.frame_links = sorted({li for li in link if li >= 0}) + [twin.tcp_index]
        self.local, self.radius = local_arr[moving], radius_arr[moving]
        self.frame = np.array([self.frame_links.index(li) for li in link_arr[moving]], dtype=int)
        self.link_names = [twin.link_name[int(li)] for li in link_arr[moving]]
        pos, orn = pb.getBasePositionAndOrientation(rid, physicsClientId=c)
        base = local_arr[~moving] @ quat_to_R(np.asarray(orn, dtype=float)).T + np.asarray(pos, dtype=float)
        #: (inscribed radius, solid name) of every base shape whose centre is inside a solid
        self.base_in = [(float(radius_arr[~moving][k]), name) for name, m in self.solids.items()
                        for k in np.flatnonzero(m.contains(base))]

    def frames_now(self) -> list[float]:
        """The state the twin is at, as this test needs it: the links' inertial frames (position,
        xyzw quaternion: 7 numbers each) and the TCP position, flat (one PyBullet call)."""
        twin = self.twin
        st = pb.getLinkStates(twin.robot_id, self.frame_links, computeForwardKinematics=1,
                              physicsClientId=twin.client)
        out = [v for s in st[:-1] for part in (s[0], s[1]) for v in part]
        out.extend(st[-1][4])
        return out

    def inside(self, frames: list) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """For states given by their :meth:`frames_now`: (inside (N, P, S) bool: the moving
        shapes' centres (and a held object's, last) inside each solid, their inscribed radii
        (P,), their link names (P,))."""
        n_links = len(self.frame_links) - 1
        F = np.array(frames, dtype=float).reshape(-1, 7 * n_links + 3)
        links = F[:, :7 * n_links].reshape(-1, n_links, 7)
        pos, R = links[:, :, :3], quat_to_R(links[:, :, 3:])
        k = self.frame
        pts = pos[:, k] + np.einsum("npij,pj->npi", R[:, k], self.local)
        radius, names = self.radius, list(self.link_names)
        held = self.twin.held_radius
        if held is not None:
            pts = np.concatenate([pts, F[:, None, 7 * n_links:]], axis=1)
            radius, names = np.append(radius, held), names + ["held"]
        flat = pts.reshape(-1, 3)
        inside = np.zeros(pts.shape[:2] + (len(self.solids),), dtype=bool)
        for s, m in enumerate(self.solids.values()):
            inside[:, :, s] = m.contains(flat).reshape(pts.shape[:2])
        return inside, radius, names

    def hits(self, frames: list) -> np.ndarray:
        """(N,) bool: the arm (or the held object) overlaps a solid by a shape's centre inside it."""
        if self.base_in:
            return np.ones(len(frames), dtype=bool)
        return np.asarray(self.inside(frames)[0].any(axis=(1, 2)))

    def depth(self, frames: list) -> np.ndarray:
        """(N,) minus the largest inscribed radius of a shape with its centre inside a solid (the
        arm's signed distance to the solid is at most that), +inf where there is none."""
        inside, radius, _ = self.inside(frames)
        out = np.where(inside.any(axis=2), -radius[None, :], np.inf).min(axis=1)
        if self.base_in:
            out = np.minimum(out, -max(r for r, _ in self.base_in))
        return out

    def pairs(self, frame) -> set[tuple[str, str]]:
        """The (link or "held", solid) pairs, sorted by name, that overlap at one state."""
        inside, _, names = self.inside([frame])
        found = {_pair(names[p], self.names[k]) for p, k in zip(*np.nonzero(inside[0]))}
        found |= {_pair(self.twin.link_name[-1], name) for _, name in self.base_in}
        return found


def _pair(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a <= b else (b, a)
