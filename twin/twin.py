"""The headless PyBullet digital twin of one arm in its scene.

A :class:`Twin` owns a PyBullet client in DIRECT mode (or borrows one passed explicitly), loads
the robot's URDF (generated from a parameter set, or any URDF file with its mesh paths made
absolute), places the scene's obstacles, and answers the questions the planners and the bridge
ask: where is the TCP, does this joint state collide, how much clearance is left. Link and joint
names come from the robot's model (:class:`armtwin.urdf.RobotModel`): the joint vector is the
chain's movable joints base to tip, the TCP is the chain's tip link, the world frame is the
chain's base frame; joints off the chain stay at the model's holds.

Self-collision is checked between every pair of links except an explicit list of pairs that may
touch (``allowed_pairs``: parent/child links, the root on the ground and, for a URDF robot, the
pairs in contact at every sampled pose, ``touching_pairs``: what an SRDF's
``disable_collisions`` lists), the way MoveIt's setup assistant keeps its disabled-collision
list. After every joint reset the twin runs ``performCollisionDetection`` before reading
contacts: PyBullet otherwise reports the previous state's contacts.
"""

from __future__ import annotations

from typing import Any, Sequence

import itertools
import os
import tempfile

import numpy as np
from numpy.typing import ArrayLike
from ._bullet import pb, quiet_output

from armtwin.errors import ArmtwinError
from armtwin.io import read_text_file
from armtwin.urdf import ParameterSet, Robot, UrdfRobot, load_robot

from .contact import CONTACT_TOLERANCE, confirmed
from .interior import Interior
from .rounding import PYBULLET_MARGIN, shape_margin
from .scene import GROUND_NAME, Obstacle, Scene, robot_scene
from .scene_bodies import ground_body
from .solid import SolidMesh, Topology, mesh_topology
from .touching import TOUCH_SAMPLES, base_pose, touching_pairs



_OBSTACLE_RGBA = (0.55, 0.6, 0.65, 1.0)
_GROUND_RGBA = (0.92, 0.92, 0.9, 1.0)
_COLLISION_RGBA = (0.9, 0.1, 0.1, 1.0)
_HELD_RGBA = (0.1, 0.7, 0.2, 1.0)


class Twin:
    """A headless PyBullet twin of ``robot`` (a ParameterSet, a robot name/TOML, or a URDF path).

    ``scene`` is a :class:`Scene`, a scene name/TOML path, or None. With ``client`` given, the
    twin borrows that PyBullet client (and resets its simulation first); otherwise it connects its
    own DIRECT client and disconnects it on :meth:`close`.

    ``unchecked``: pairs of names (links, obstacles) the twin does not check beyond the adjacent
    links — for a caller that knows their verdicts are wrong (the correction loop, where the real
    arm stands in a state this parameter set puts them in contact); ``unchecked_pairs`` keeps them.
    """

    def __init__(self, robot: Any, scene: Any = None, *, client: int | None = None, urdf_path: str | os.PathLike | None = None,
                 unchecked: Any = ()):
        self.params: Robot = robot if isinstance(robot, (ParameterSet, UrdfRobot)) else load_robot(robot)
        #: the robot's kinematic model: joint and link names, the chain base -> tip
        self.model = self.params.model()
        self.scene: Scene = robot_scene(scene, self.params)
        self._owns_client = client is None
        if client is None:
            client = int(pb.connect(pb.DIRECT))
            if client < 0:
                raise ArmtwinError("cannot start a PyBullet DIRECT client")
        else:
            pb.resetSimulation(physicsClientId=client)
        self.client: int = client
        self._closed = False
        self.urdf_text = read_text_file(urdf_path, "URDF file") if urdf_path else self.params.urdf()
        self.robot_id = self._load_urdf(self.urdf_text)
        self._index_links()
        self._thin_links()
        self.obstacle_ids: dict[str, int] = {}
        #: mesh obstacles' topology; the closed ones are solids (see :mod:`armtwin.twin.solid`)
        self.mesh_topology: dict[str, Topology] = {}
        self.solids: dict[str, SolidMesh] = {}
        self._build_scene()
        self.interior = Interior(self)
        self.solid_names: tuple[str, ...] = self.interior.names
        self.unchecked_pairs = self._unchecked(unchecked)
        self._held_id: int | None = None
        self.held_radius: float | None = None
        self._q = np.full(self.model.nq, np.nan)
        #: link pairs (and link-ground pairs) in contact at every sampled pose (a URDF robot's; excluded)
        self.touching_pairs: tuple[tuple[str, str], ...] = touching_pairs(self, TOUCH_SAMPLES) \
            if isinstance(self.params, UrdfRobot) else ()
        self.allowed_pairs = self._allowed_pairs() | self.unchecked_pairs
        self._apply_filters()
        self.set_q(self.params.home)

    # ------------------------------------------------------------------ set-up
    def _load_urdf(self, text: str) -> int:
        fd, path = tempfile.mkstemp(prefix="armtwin-", suffix=".urdf")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            # implicit cylinders: exact shapes (the default is a tessellated hull, which breaks the
            # rotational symmetry of the base that the table builder relies on)
            flags = pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_IMPLICIT_CYLINDER
            # the chain's base frame is the world frame (its pose in the root link is constant)
            pos, orn = base_pose(np.linalg.inv(self.model.root2base))
            self._root_pose = (np.array(pos), np.array(orn))
            try:
                with quiet_output():
                    rid = pb.loadURDF(path, basePosition=pos, baseOrientation=orn, useFixedBase=True, flags=flags,
                                      physicsClientId=self.client)
            except pb.error as exc:
                raise ArmtwinError(f"{self.model.where}: PyBullet cannot load the robot URDF ({exc})") from None
        finally:
            os.unlink(path)
        if rid < 0:
            raise ArmtwinError("PyBullet could not load the robot URDF")
        return rid

    def _index_links(self) -> None:
        c, rid = self.client, self.robot_id
        self.link_index: dict[str, int] = {pb.getBodyInfo(rid, physicsClientId=c)[0].decode(): -1}
        self.joint_index: dict[str, int] = {}
        self.parent_of: dict[str, str] = {}
        for j in range(pb.getNumJoints(rid, physicsClientId=c)):
            info = pb.getJointInfo(rid, j, physicsClientId=c)
            jname, link = info[1].decode(), info[12].decode()
            self.link_index[link] = j
            self.joint_index[jname] = j
            parent = info[16]
            self.parent_of[link] = next(n for n, i in self.link_index.items() if i == parent)
        m = self.model
        missing = [n for n in m.chain_links if n not in self.link_index]
        if missing:
            raise ArmtwinError(f"URDF has no link named {missing[0]!r}; expected the chain's links "
                               f"{', '.join(m.chain_links)}")
        lost = [n for n in (*m.joint_names, *m.held) if n not in self.joint_index]
        if lost:
            raise ArmtwinError(f"URDF has no joint named {lost[0]!r}; expected the chain's joints "
                               f"{', '.join(m.joint_names)}")
        self.link_name = {i: n for n, i in self.link_index.items()}
        self.movable = [self.joint_index[n] for n in m.joint_names]
        #: the link PyBullet loads as the body's base (the URDF's root link)
        self.root_name = self.link_name[-1]
        self.tcp_index = self.link_index[m.tip]
        for name, value in m.held.items():          # joints off the chain stay where the model holds them
            pb.resetJointState(rid, self.joint_index[name], value + m.joint(name).offset, physicsClientId=c)

    def _build_scene(self) -> None:
        if self.scene.ground_z is not None:
            self.obstacle_ids[GROUND_NAME] = self._make_ground(self.scene.ground_z)
        for ob in self.scene.obstacles:
            self.obstacle_ids[ob.name] = self._make_obstacle(ob)
        self.body_name = {bid: name for name, bid in self.obstacle_ids.items()}
        #: concave mesh obstacles: their contacts are also asked for fresh (see _mesh_hits)
        self.mesh_ids = {ob.name: self.obstacle_ids[ob.name] for ob in self.scene.obstacles if ob.shape == "mesh"}

    def _make_obstacle(self, ob: Obstacle) -> int:
        if ob.shape == "box" and ob.size is not None:
            half = [s / 2 for s in ob.size]
            bid = self._make_body(pb.GEOM_BOX, {"halfExtents": half}, ob.position, ob.rpy)
            self._thin_box(bid, -1, half)
            return bid
        if ob.shape == "sphere":
            return self._make_body(pb.GEOM_SPHERE, {"radius": ob.radius}, ob.position, ob.rpy)
        if ob.shape == "cylinder":
            col = {"radius": ob.radius, "height": ob.length}
            vis = {"radius": ob.radius, "length": ob.length}
            return self._make_body(pb.GEOM_CYLINDER, col, ob.position, ob.rpy, visual_kw=vis)
        verts, faces = ob.load_mesh()
        kw = {"vertices": verts.tolist(), "indices": faces.reshape(-1).tolist()}
        bid = self._make_body(pb.GEOM_MESH, dict(kw, flags=pb.GEOM_FORCE_CONCAVE_TRIMESH), ob.position, ob.rpy,
                              visual_kw=kw)
        topo = self.mesh_topology[ob.name] = mesh_topology(verts, faces)
        if topo.closed:     # a solid: placed as PyBullet placed the body
            pos, orn = pb.getBasePositionAndOrientation(bid, physicsClientId=self.client)
            R = np.array(pb.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
            self.solids[ob.name] = SolidMesh(verts @ R.T + np.asarray(pos), faces)
        return bid

    def _make_ground(self, z: float) -> int:
        """The half-space below the table plane z (:func:`~armtwin.twin.scene_bodies.ground_body`)."""
        return ground_body(self.client, z, _GROUND_RGBA)

    def _make_body(self, geom, col_kw, pos, rpy, rgba=_OBSTACLE_RGBA, visual_kw=None) -> int:
        c = self.client
        col = pb.createCollisionShape(geom, physicsClientId=c, **col_kw)
        vis = pb.createVisualShape(geom, rgbaColor=rgba, physicsClientId=c, **(visual_kw or col_kw))
        if col < 0:
            raise ArmtwinError("PyBullet could not create an obstacle's collision shape")
        orn = pb.getQuaternionFromEuler(rpy)
        return pb.createMultiBody(0.0, col, vis, basePosition=pos, baseOrientation=orn, physicsClientId=c)

    def _unchecked(self, pairs) -> frozenset:
        names = set(self.link_index) | set(self.obstacle_ids)
        out = set()
        for pair in pairs:
            pair = tuple(sorted(str(n) for n in pair))
            if len(pair) != 2 or not set(pair) <= names or not set(pair) & set(self.link_index):
                raise ArmtwinError(f"unchecked pair {pair} must name a link and a link or obstacle of this twin; "
                                   f"expected names among {', '.join(sorted(names))}")
            out.add(pair)
        return frozenset(out)

    def _thin_box(self, body: int, link: int, half) -> None:
        """A box thinner than twice PyBullet's collision margin keeps a smaller margin (half its
        smallest half extent): with the default one its core would turn inside out, and its
        distances jump with the pose (:func:`armtwin.twin.rounding.shape_margin`)."""
        margin = shape_margin("box", half)
        if margin < PYBULLET_MARGIN:
            pb.changeDynamics(body, link, collisionMargin=margin, physicsClientId=self.client)

    def _thin_links(self) -> None:
        """:meth:`_thin_box` for the arm's links made of one box."""
        c, rid = self.client, self.robot_id
        for i in self.link_index.values():
            shapes = pb.getCollisionShapeData(rid, i, physicsClientId=c)
            if len(shapes) == 1 and shapes[0][2] == pb.GEOM_BOX:
                self._thin_box(rid, i, [0.5 * v for v in shapes[0][3][:3]])

    def _allowed_pairs(self) -> frozenset:
        pairs = {frozenset((child, parent)) for child, parent in self.parent_of.items()}
        if GROUND_NAME in self.obstacle_ids:
            pairs.add(frozenset((self.root_name, GROUND_NAME)))
        pairs |= {frozenset(p) for p in self.touching_pairs}
        return frozenset(tuple(sorted(p)) for p in pairs)

    def _apply_filters(self) -> None:
        c, rid = self.client, self.robot_id
        for a, b in self.allowed_pairs:
            ia, ib = self.link_index.get(a), self.link_index.get(b)
            if ia is not None and ib is not None:
                pb.setCollisionFilterPair(rid, rid, ia, ib, 0, physicsClientId=c)
            else:
                link, body = (a, b) if ia is not None else (b, a)
                pb.setCollisionFilterPair(rid, self.obstacle_ids[body], self.link_index[link], -1, 0, physicsClientId=c)

    # ------------------------------------------------------------------ solids
    def solid_depth(self, Q: ArrayLike) -> np.ndarray:
        """(N,) for joint states ``Q`` (N, nq) the caller validated: where a shape of the arm (or
        the held object) has its centre inside a solid mesh, minus the largest inscribed radius of
        such a shape (the signed distance is at most that: the state is at least that deep in the
        solid); +inf elsewhere. PyBullet's distances see only the meshes' surfaces."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.model.nq)
        out = np.full(len(Q), np.inf)
        if not self.solids or len(Q) == 0:
            return out
        frames = []
        for q in Q.tolist():
            self.set_q_unchecked(q)
            frames.append(self.interior.frames_now())
        return self.interior.depth(frames)

    def obstacle_kinds(self) -> dict[str, str]:
        """What each obstacle (the ground too) is to the collision checks, in words."""
        out = {}
        if self.scene.ground_z is not None:
            z = self.scene.ground_z
            top = float(self.link_bounds()[0, 1, 2])
            out[GROUND_NAME] = (f"half-space: everything below z = {z:g} m is solid (the fixed base may touch it)"
                                + (f"; it lies above the base's top (z = {top:.3g} m): the base is mounted through "
                                   "it and every moving link below it collides" if z > top else ""))
        for ob in self.scene.obstacles:
            topo = self.mesh_topology.get(ob.name)
            out[ob.name] = topo.describe() if topo is not None else f"{ob.shape}: a solid"
        return out

    @property
    def checked_pairs(self) -> list[tuple[str, str]]:
        """Every (link, link) and (link, obstacle) pair the twin checks."""
        links = sorted(self.link_index, key=lambda name: self.link_index[name])
        pairs = [(min(a, b), max(a, b)) for a, b in itertools.combinations(links, 2)]
        pairs += [(min(l, o), max(l, o)) for l in links for o in self.obstacle_ids]
        return [p for p in pairs if p not in self.allowed_pairs]

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> np.ndarray:
        return self._q.copy()

    def set_q(self, q: ArrayLike) -> None:
        """Set the joints (validated against the parameter set's limits)."""
        q = self.params.check_q(q)
        self.set_q_unchecked(q)

    def set_q_unchecked(self, q: Sequence[float] | np.ndarray) -> None:
        """Set the joints without validating them (batch code that validated already)."""
        pb.resetJointStatesMultiDof(
            self.robot_id, self.movable, [[float(v)] for v in q], physicsClientId=self.client
        )
        self._q = np.array(q, dtype=float)
        if self._held_id is not None:
            pb.resetBasePositionAndOrientation(
                self._held_id, self._tcp_now(), (0, 0, 0, 1), physicsClientId=self.client
            )

    def _maybe_set(self, q) -> None:
        if q is not None:
            self.set_q(q)

    def _tcp_now(self) -> tuple:
        return pb.getLinkState(self.robot_id, self.tcp_index, computeForwardKinematics=1, physicsClientId=self.client)[4]

    def tcp(self, q: ArrayLike | None = None) -> np.ndarray:
        """World (= base frame) position of the chain's tip link (a family's ``tcp``)."""
        self._maybe_set(q)
        return np.array(self._tcp_now(), dtype=float)

    def link_bounds(self, q: ArrayLike | None = None) -> np.ndarray:
        """(L, 2, 3): the world-frame axis-aligned box (min, max) of every robot link's collision
        shapes, the base first (what a picture of the arm must hold)."""
        self._maybe_set(q)
        c, rid = self.client, self.robot_id
        return np.array([pb.getAABB(rid, i, physicsClientId=c) for i in sorted(self.link_name)], dtype=float)

    def link_poses(self, q: ArrayLike | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World (= base frame) pose of every link's URDF frame, base first: name -> (xyz (3,),
        quaternion x, y, z, w (4,)). The chain's base is the world frame (the root too, unless the
        chain starts above it); ``parent_of`` gives the tree
        (what a ROS ``/tf`` of the arm publishes)."""
        self._maybe_set(q)
        c, rid = self.client, self.robot_id
        order = sorted(self.link_name)
        joints = [i for i in order if i >= 0]
        states = pb.getLinkStates(rid, joints, computeForwardKinematics=1, physicsClientId=c) if joints else []
        out = {self.link_name[-1]: (self._root_pose[0].copy(), self._root_pose[1].copy())}
        for i, st in zip(joints, states):
            out[self.link_name[i]] = (np.array(st[4], dtype=float), np.array(st[5], dtype=float))
        return out

    def obstacle_bounds(self) -> np.ndarray:
        """(K, 2, 3): the axis-aligned box (min, max) of every obstacle of the scene (not the table)."""
        boxes = [pb.getAABB(bid, -1, physicsClientId=self.client) for name, bid in self.obstacle_ids.items()
                 if name != GROUND_NAME]
        return np.array(boxes, dtype=float).reshape(-1, 2, 3)

    @property
    def held_id(self) -> int | None:
        """PyBullet body id of the held sphere, or None."""
        return self._held_id

    def set_held(self, radius: float | None) -> None:
        """Attach a held sphere of ``radius`` (m) at the TCP, or remove it with None.

        The held object collides with the scene's obstacles (not with the gripper holding it).
        """
        c = self.client
        if self._held_id is not None:
            pb.removeBody(self._held_id, physicsClientId=c)
            self._held_id = None
            self.held_radius = None
        if radius is None:
            return
        if not np.isfinite(radius) or radius <= 0:
            raise ArmtwinError(f"held object radius must be > 0 m; got {radius}")
        self._held_id = self._make_body(pb.GEOM_SPHERE, {"radius": float(radius)}, self._tcp_now(), (0, 0, 0), _HELD_RGBA)
        self.held_radius = float(radius)
        for j in list(self.link_index.values()):
            pb.setCollisionFilterPair(self.robot_id, self._held_id, j, -1, 0, physicsClientId=c)

    # ------------------------------------------------------------------ collision
    def _contacts_now(self) -> list[tuple[str, str]]:
        c, rid = self.client, self.robot_id
        pb.performCollisionDetection(physicsClientId=c)
        found = set()
        for pt in pb.getContactPoints(bodyA=rid, physicsClientId=c):
            if confirmed(pt, c):
                a = self.link_name[pt[3]]
                b = self.link_name[pt[4]] if pt[2] == rid else self.body_name.get(pt[2], "?")
                found.add(tuple(sorted((a, b))))
        for link, name in self._mesh_hits():
            found.add(tuple(sorted((link, name))))
        if self._held_id is not None:
            for name in self._held_hits():
                found.add(tuple(sorted(("held", name))))
        if self.solids:
            found.update(self.interior.pairs(self.interior.frames_now()))
        return sorted(found)

    def _mesh_hits(self) -> list[tuple[str, str]]:
        """(link, mesh obstacle) pairs in penetration, by fresh closest-point queries. A concave
        mesh's contact manifold can miss a shallow penetration depending on the state checked
        before, and confirming reported contacts cannot add a missed one; asking the distance
        directly makes the verdict independent of the order of checks."""
        c, rid = self.client, self.robot_id
        hits = []
        for name, bid in self.mesh_ids.items():
            for pt in pb.getClosestPoints(rid, bid, 0.0, physicsClientId=c):
                if pt[8] < -CONTACT_TOLERANCE:
                    hits.append((self.link_name[pt[3]], name))
        return hits

    def _held_hits(self) -> list[str]:
        """Obstacles the held object penetrates (closest-point queries: PyBullet generates no
        contacts between two static bodies)."""
        c, held = self.client, self._held_id
        hits = []
        for name, bid in self.obstacle_ids.items():
            pts = pb.getClosestPoints(held, bid, 0.0, physicsClientId=c)
            if any(pt[8] < -CONTACT_TOLERANCE for pt in pts):
                hits.append(name)
        return hits

    def contacts(self, q: ArrayLike | None = None) -> list[tuple[str, str]]:
        """Colliding pairs (link or obstacle names, sorted) at ``q`` (or the current state)."""
        self._maybe_set(q)
        return self._contacts_now()

    def in_collision(self, q: ArrayLike | None = None) -> bool:
        return bool(self.contacts(q))

    def check_batch(self, Q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Collision flags (N,) and TCP positions (N, 3) for joint states ``Q`` (N, nq).

        Every row is validated against the joint limits first.
        """
        Q = np.asarray(Q, dtype=float)
        nq = self.model.nq
        if Q.ndim != 2 or Q.shape[1] != nq:
            raise ArmtwinError(f"check_batch expects joint states of shape (N, {nq}); got {Q.shape}")
        ok = self.params.within_limits(Q) & np.all(np.isfinite(Q), axis=1)
        if not np.all(ok):
            bad = int(np.flatnonzero(~ok)[0])
            self.params.check_q(Q[bad], what=f"joint state {bad}")
        c, rid, movable, tcp_i = self.client, self.robot_id, self.movable, self.tcp_index
        held = self._held_id
        collides = np.zeros(len(Q), dtype=bool)
        tcp = np.empty((len(Q), 3))
        reset, detect, contacts, link_state = (
            pb.resetJointStatesMultiDof, pb.performCollisionDetection, pb.getContactPoints, pb.getLinkState,
        )
        tol = -CONTACT_TOLERANCE
        later, frames = [], []          # states the surfaces leave free: inside a solid mesh?
        rows = Q[:, :, None].tolist()
        for i in range(len(Q)):
            reset(rid, movable, rows[i], physicsClientId=c)
            pos = link_state(rid, tcp_i, computeForwardKinematics=1, physicsClientId=c)[4]
            tcp[i] = pos
            if held is not None:
                pb.resetBasePositionAndOrientation(held, pos, (0, 0, 0, 1), physicsClientId=c)
            detect(physicsClientId=c)
            hit = any(pt[8] < tol and confirmed(pt, c) for pt in contacts(bodyA=rid, physicsClientId=c))
            if not hit and self.mesh_ids:
                hit = bool(self._mesh_hits())
            if not hit and held is not None:
                hit = bool(self._held_hits())
            if not hit and self.solids:
                later.append(i)
                frames.append(self.interior.frames_now())
            collides[i] = hit
        if later:
            collides[later] = self.interior.hits(frames)
        if len(Q):
            self._q = Q[-1].copy()
        return collides, tcp

    def collides_unchecked(self, Q: ArrayLike) -> np.ndarray:
        """Collision flags (N,) for joint states ``Q`` (N, nq) whose limits the caller has
        validated: the shortest loop (reset, ``performCollisionDetection``,
        ``getContactPoints``, each contact :func:`confirmed`). The same verdicts as
        :meth:`check_batch`; with a held object it is :meth:`check_batch`."""
        Q = np.asarray(Q, dtype=float)
        if self._held_id is not None:
            return self.check_batch(Q)[0]
        c, rid, mv = self.client, self.robot_id, self.movable
        reset, detect, contacts = pb.resetJointStatesMultiDof, pb.performCollisionDetection, pb.getContactPoints
        tol = -CONTACT_TOLERANCE
        out = np.zeros(len(Q), dtype=bool)
        later, frames = [], []
        rows = Q.reshape(len(Q), -1)[:, :, None].tolist()
        for i in range(len(Q)):
            reset(rid, mv, rows[i], physicsClientId=c)
            detect(physicsClientId=c)
            for pt in contacts(bodyA=rid, physicsClientId=c):
                if pt[8] < tol and confirmed(pt, c):
                    out[i] = True
                    break
            else:
                if self.mesh_ids and self._mesh_hits():
                    out[i] = True
                elif self.solids:
                    later.append(i)
                    frames.append(self.interior.frames_now())
        if later:
            out[later] = self.interior.hits(frames)
        if len(Q):
            self._q = Q[-1].copy()
        return out

    def spec(self) -> Any:
        """A picklable description of this twin (:class:`~armtwin.twin.pool.TwinSpec`) from
        which a worker process builds an identical one."""
        from .pool import TwinSpec

        return TwinSpec(self.params.to_toml(), self.urdf_text, self.scene, self.held_radius,
                        tuple(sorted(self.unchecked_pairs)))

    def clearance(self, q: ArrayLike | None = None, max_distance: float = 1.0) -> float:
        """Smallest signed distance (m) over all checked pairs; <= 0 when in contact."""
        self._maybe_set(q)
        return self._clearance_now(max_distance)

    def clearance_batch(self, Q: ArrayLike, max_distance: float = 1.0) -> np.ndarray:
        """:meth:`clearance` (N,) at joint states ``Q`` (N, nq) whose limits the caller has
        validated (distances at or above ``max_distance`` read as it)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.model.nq)
        out = np.empty(len(Q))
        for i, q in enumerate(Q):
            self.set_q_unchecked(q)
            out[i] = self._clearance_now(max_distance)
        return out

    def _clearance_now(self, max_distance: float) -> float:
        c = self.client
        queries = getattr(self, "_pair_queries", None)
        if queries is None:              # (bodyA, bodyB, linkA, linkB) of every checked pair
            rid = self.robot_id
            queries = []
            for a, b in self.checked_pairs:
                ia, ib = self.link_index.get(a), self.link_index.get(b)
                if ia is not None and ib is not None:
                    queries.append((rid, rid, ia, ib))
                else:
                    link, body = (a, b) if ia is not None else (b, a)
                    queries.append((rid, self.obstacle_ids[body], self.link_index[link], -1))
            self._pair_queries = queries
        best = max_distance
        closest = pb.getClosestPoints
        for ba, bb, la, lb in queries:
            for pt in closest(ba, bb, best, la, lb, physicsClientId=c):
                best = min(best, pt[8])
        if self._held_id is not None:
            for bid in self.obstacle_ids.values():
                for pt in pb.getClosestPoints(self._held_id, bid, max_distance, physicsClientId=c):
                    best = min(best, pt[8])
        if self.solids:     # PyBullet measures to a mesh's surface; inside a solid it is negative
            best = min(best, float(self.solid_depth(self._q[None])[0]))
        return float(best)

    # ------------------------------------------------------------------ pictures
    def add_marker(self, xyz: Sequence[float] | np.ndarray, radius: float = 0.01, rgba: Sequence[float] = (0.1, 0.8, 0.2, 1.0)) -> int:
        """A visual-only sphere (no collision shape: it never affects collision queries)."""
        vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=float(radius), rgbaColor=rgba, physicsClientId=self.client)
        return pb.createMultiBody(0.0, -1, vis, basePosition=[float(v) for v in xyz], physicsClientId=self.client)

    def remove_marker(self, marker_id: int) -> None:
        pb.removeBody(marker_id, physicsClientId=self.client)

    def render(self, q: ArrayLike | None = None, width: int = 640, height: int = 480, highlight: bool = True,
               camera: dict | None = None, points: Any = ()) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of the twin, rendered headless (TinyRenderer).

        Links in collision are drawn red when ``highlight`` is set; ``points`` ``(xyz, radius_m,
        rgb)`` are drawn as discs over the picture, as rings where the arm or an obstacle hides them.
        """
        from .render import render_rgb

        self._maybe_set(q)
        return render_rgb(self, width, height, highlight=highlight, camera=camera, points=points)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._owns_client:
            try:
                pb.disconnect(physicsClientId=self.client)
            except pb.error:
                pass

    def __enter__(self) -> "Twin":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
