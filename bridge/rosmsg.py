"""The stream as ROS 2 messages (CDR), one channel set for MCAP files and the live Foxglove
server alike.

| topic | type | what |
|---|---|---|
| ``/joint_states`` | ``sensor_msgs/msg/JointState`` | measured joints by name (rad, m), velocities where known |
| ``/joint_commands`` | ``sensor_msgs/msg/JointState`` | the command of each cycle that sent one |
| ``/tf`` | ``tf2_msgs/msg/TFMessage`` | every link's URDF frame relative to its parent, from the twin |
| ``/armtwin/tcp`` | ``geometry_msgs/msg/PoseStamped`` | the twin's TCP frame at the measured joints |
| ``/armtwin/tcp_measured`` | ``geometry_msgs/msg/PoseWithCovarianceStamped`` | a TCP measurement (position; its variance on the diagonal, orientation not measured) |
| ``/diagnostics`` | ``diagnostic_msgs/msg/DiagnosticArray`` | the twin's verdict (ERROR in collision, WARN on stale or faulty feedback), flags, contacts |
| ``/robot_description`` | ``std_msgs/msg/String`` | the URDF text (once, at the start) |
| ``/armtwin/scene`` | ``foxglove_msgs/msg/SceneUpdate`` | the scene's obstacles as cubes, spheres, cylinders, triangle meshes; the table (once) |
| ``/armtwin/estimate`` | ``sensor_msgs/msg/JointState`` | the online estimate (``--correct``) as a named array: ``name`` the parameters, ``position`` the estimate, ``velocity`` its standard errors, ``effort`` the twin's values (m); its state on ``/diagnostics`` (``armtwin/estimator``) |

Messages are encoded with rosbags' type store (its ROS 2 Humble definitions; the Foxglove scene
types registered from :data:`FOXGLOVE_MSGS`, the field order of foxglove-sdk's own schema), so
every schema in a file is ``ros2msg`` text and every message CDR: ``rosbags``, ``mcap-ros2-support``,
``ros2 bag`` and Foxglove read it. Stamps are the samples' Unix times.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from armtwin.errors import ArmtwinError

from .stream import Estimate, Observation, RunInfo, Sample

#: the ROS 2 definitions of foxglove_msgs/msg/SceneUpdate and the types it uses (the field
#: names, types and order of foxglove-sdk's SceneUpdate schema; tests compare them)
FOXGLOVE_MSGS = {
    "foxglove_msgs/msg/Color": "float64 r\nfloat64 g\nfloat64 b\nfloat64 a\n",
    "foxglove_msgs/msg/KeyValuePair": "string key\nstring value\n",
    "foxglove_msgs/msg/ArrowPrimitive": (
        "geometry_msgs/Pose pose\nfloat64 shaft_length\nfloat64 shaft_diameter\nfloat64 head_length\n"
        "float64 head_diameter\nfoxglove_msgs/Color color\n"),
    "foxglove_msgs/msg/CubePrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfoxglove_msgs/Color color\n",
    "foxglove_msgs/msg/SpherePrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfoxglove_msgs/Color color\n",
    "foxglove_msgs/msg/CylinderPrimitive": (
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfloat64 bottom_scale\nfloat64 top_scale\n"
        "foxglove_msgs/Color color\n"),
    "foxglove_msgs/msg/LinePrimitive": (
        "uint8 LINE_STRIP=0\nuint8 LINE_LOOP=1\nuint8 LINE_LIST=2\nuint8 type\ngeometry_msgs/Pose pose\n"
        "float64 thickness\nbool scale_invariant\ngeometry_msgs/Point[] points\nfoxglove_msgs/Color color\n"
        "foxglove_msgs/Color[] colors\nuint32[] indices\n"),
    "foxglove_msgs/msg/TriangleListPrimitive": (
        "geometry_msgs/Pose pose\ngeometry_msgs/Point[] points\nfoxglove_msgs/Color color\n"
        "foxglove_msgs/Color[] colors\nuint32[] indices\n"),
    "foxglove_msgs/msg/TextPrimitive": (
        "geometry_msgs/Pose pose\nbool billboard\nfloat64 font_size\nbool scale_invariant\n"
        "foxglove_msgs/Color color\nstring text\n"),
    "foxglove_msgs/msg/ModelPrimitive": (
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nfoxglove_msgs/Color color\nbool override_color\n"
        "string url\nstring media_type\nuint8[] data\n"),
    "foxglove_msgs/msg/SceneEntityDeletion": (
        "uint8 MATCHING_ID=0\nuint8 ALL=1\nbuiltin_interfaces/Time timestamp\nuint8 type\nstring id\n"),
    "foxglove_msgs/msg/SceneEntity": (
        "builtin_interfaces/Time timestamp\nstring frame_id\nstring id\nbuiltin_interfaces/Duration lifetime\n"
        "bool frame_locked\nfoxglove_msgs/KeyValuePair[] metadata\nfoxglove_msgs/ArrowPrimitive[] arrows\n"
        "foxglove_msgs/CubePrimitive[] cubes\nfoxglove_msgs/SpherePrimitive[] spheres\n"
        "foxglove_msgs/CylinderPrimitive[] cylinders\nfoxglove_msgs/LinePrimitive[] lines\n"
        "foxglove_msgs/TriangleListPrimitive[] triangles\nfoxglove_msgs/TextPrimitive[] texts\n"
        "foxglove_msgs/ModelPrimitive[] models\n"),
    "foxglove_msgs/msg/SceneUpdate": "foxglove_msgs/SceneEntityDeletion[] deletions\nfoxglove_msgs/SceneEntity[] entities\n",
}

JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
DIAGNOSTICS = "diagnostic_msgs/msg/DiagnosticArray"
STRING = "std_msgs/msg/String"
SCENE_UPDATE = "foxglove_msgs/msg/SceneUpdate"

#: topic -> ROS 2 type of every channel armtwin writes
TOPICS = {
    "/joint_states": JOINT_STATE, "/joint_commands": JOINT_STATE, "/tf": TF_MESSAGE, "/armtwin/tcp": POSE_STAMPED,
    "/armtwin/tcp_measured": POSE_COV_STAMPED, "/diagnostics": DIAGNOSTICS, "/robot_description": STRING,
    "/armtwin/scene": SCENE_UPDATE, "/armtwin/estimate": JOINT_STATE,
}
#: topics of a run that estimates its twin's parameters (``RunInfo.estimates``) only
ESTIMATE_TOPICS = ("/armtwin/estimate",)
#: topics published once at the start (a live server sends them again to every new subscriber)
LATCHED = ("/robot_description", "/armtwin/scene")

_OBSTACLE_RGBA = (0.55, 0.6, 0.65, 0.9)
_GROUND_RGBA = (0.92, 0.92, 0.9, 0.6)


def import_rosbags():
    """rosbags' type system, or the ArmtwinError naming the extra."""
    try:
        import rosbags.typesys as typesys
    except ImportError:
        raise ArmtwinError("writing or reading ROS 2 messages needs rosbags, mcap and mcap-ros2-support; install "
                           "them with: pip install 'armtwin[ros]'") from None
    return typesys


def typestore():
    """A rosbags type store with the ROS 2 Humble types and the Foxglove scene types."""
    typesys = import_rosbags()
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    types: dict = {}
    for name, text in FOXGLOVE_MSGS.items():
        types.update(typesys.get_types_from_msg(text, name))
    store.register(types)
    return store


@dataclass(frozen=True)
class Channel:
    """One channel: its topic, ROS 2 type and ``ros2msg`` schema text."""

    topic: str
    type: str
    schema: str


def _stamp(T, t: float):
    ns = to_ns(t)
    return T["builtin_interfaces/msg/Time"](sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def to_ns(t: float) -> int:
    """Unix seconds as integer nanoseconds (0 for a time before 1970 or not finite)."""
    if not np.isfinite(t) or t <= 0:
        return 0
    return int(round(float(t) * 1e9))


def quat_mul(a, b) -> np.ndarray:
    """The product of quaternions ``a * b`` (x, y, z, w)."""
    ax, ay, az, aw = (float(v) for v in a)
    bx, by, bz, bw = (float(v) for v in b)
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def quat_rotate(q, v) -> np.ndarray:
    """Vector ``v`` rotated by the unit quaternion ``q`` (x, y, z, w): v + 2w (u x v) + 2 u x (u x v)."""
    ux, uy, uz, w = (float(c) for c in q)
    vx, vy, vz = (float(c) for c in v)
    tx, ty, tz = 2.0 * (uy * vz - uz * vy), 2.0 * (uz * vx - ux * vz), 2.0 * (ux * vy - uy * vx)
    return np.array([vx + w * tx + uy * tz - uz * ty, vy + w * ty + uz * tx - ux * tz, vz + w * tz + ux * ty - uy * tx])


def relative_pose(parent, child) -> tuple[np.ndarray, np.ndarray]:
    """``parent2child`` from the world poses ``world2parent`` and ``world2child`` ((xyz, xyzw) each)."""
    pp, pq = parent
    cp, cq = child
    inv = (-float(pq[0]), -float(pq[1]), -float(pq[2]), float(pq[3]))
    d = (float(cp[0]) - float(pp[0]), float(cp[1]) - float(pp[1]), float(cp[2]) - float(pp[2]))
    return quat_rotate(inv, d), quat_mul(inv, cq)


class RosEncoder:
    """Turns samples and observations of one run into ``(topic, cdr bytes, log time ns)``."""

    def __init__(self, info: RunInfo):
        self.info = info
        self.store = typestore()
        self.T = self.store.types
        self.channels = [Channel(topic, typ, self.store.generate_msgdef(typ, ros_version=2)[0])
                         for topic, typ in TOPICS.items() if topic not in ESTIMATE_TOPICS or info.estimates]

    def _encode(self, msg, typ: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, typ))

    def _header(self, t: float, frame: str = ""):
        return self.T["std_msgs/msg/Header"](stamp=_stamp(self.T, t), frame_id=frame)

    def _pose(self, xyz, quat=(0.0, 0.0, 0.0, 1.0)):
        T = self.T
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
            orientation=T["geometry_msgs/msg/Quaternion"](x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                                                          w=float(quat[3])))

    def _joints(self, t: float, names, q, dq=None) -> bytes:
        msg = self.T[JOINT_STATE](header=self._header(t), name=list(names), position=np.asarray(q, dtype=np.float64),
                                  velocity=np.asarray([] if dq is None else dq, dtype=np.float64),
                                  effort=np.zeros(0, dtype=np.float64))
        return self._encode(msg, JOINT_STATE)

    # --- the messages of the run -----------------------------------------------------------------
    def start(self) -> list[tuple[str, bytes, int]]:
        """The latched messages: the URDF and the scene, stamped with the start time."""
        t = self.info.start_unix
        ns = to_ns(t)
        urdf = self._encode(self.T[STRING](data=self.info.urdf), STRING)
        return [("/robot_description", urdf, ns), ("/armtwin/scene", self.scene_update(t), ns)]

    def sample(self, s: Sample) -> list[tuple[str, bytes, int]]:
        """``/joint_states``, ``/joint_commands`` (with a command), ``/tf`` and ``/armtwin/tcp``
        (with link poses), ``/diagnostics``."""
        ns = to_ns(s.t)
        out = [("/joint_states", self._joints(s.t, s.joint_names, s.q, s.dq), ns)]
        if s.q_cmd is not None:
            out.append(("/joint_commands", self._joints(s.t, s.joint_names, s.q_cmd), ns))
        root = self.info.root
        if s.links:
            out.append(("/tf", self.tf(s.t, s.links), ns))
            tcp_quat = s.links["tcp"][1] if "tcp" in s.links else (0.0, 0.0, 0.0, 1.0)
        else:
            tcp_quat = (0.0, 0.0, 0.0, 1.0)
        if np.all(np.isfinite(s.tcp)):
            pose = self.T[POSE_STAMPED](header=self._header(s.t, root), pose=self._pose(s.tcp, tcp_quat))
            out.append(("/armtwin/tcp", self._encode(pose, POSE_STAMPED), ns))
        out.append(("/diagnostics", self.diagnostics(s), ns))
        return out

    def observation(self, o: Observation) -> list[tuple[str, bytes, int]]:
        """``/armtwin/tcp_measured`` (and the joints it was measured at on ``/joint_states``)."""
        T = self.T
        cov = np.zeros(36)
        if o.sigma is not None:
            cov[[0, 7, 14]] = np.asarray(o.sigma, dtype=float) ** 2
        msg = T[POSE_COV_STAMPED](header=self._header(o.t, self.info.root),
                                  pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self._pose(o.tcp), covariance=cov))
        ns = to_ns(o.t)
        return [("/joint_states", self._joints(o.t, o.joint_names, o.q), ns),
                ("/armtwin/tcp_measured", self._encode(msg, POSE_COV_STAMPED), ns)]

    def estimate(self, e: Estimate) -> list[tuple[str, bytes, int]]:
        """``/armtwin/estimate`` (a JointState as a named array: estimate, standard errors, the
        twin's values) and the estimator's status on ``/diagnostics``."""
        T = self.T
        ns = to_ns(e.t)
        msg = T[JOINT_STATE](header=self._header(e.t), name=list(e.names), position=np.asarray(e.p, dtype=np.float64),
                             velocity=np.asarray(e.std, dtype=np.float64), effort=np.asarray(e.twin_p, dtype=np.float64))
        KV = T["diagnostic_msgs/msg/KeyValue"]
        values: list[Any] = [KV(key="twin_version", value=str(int(e.twin_version))),
                             KV(key="condition_number", value=f"{e.condition_number:.6g}"),
                             KV(key="accepted", value=str(int(e.n_accepted))),
                             KV(key="rejected", value=str(int(e.n_rejected))),
                             KV(key="moved_sigmas", value=f"{e.moved_sigmas:.4g}"),
                             KV(key="tcp_effect_m", value=f"{e.tcp_effect_m:.6g}")]
        values += [KV(key=n, value=f"{v:.6f} +- {s:.6f}") for n, v, s in zip(e.names, e.p, e.std)]
        status = T["diagnostic_msgs/msg/DiagnosticStatus"](level=0, name="armtwin/estimator",
                                                          message=e.note or f"twin {e.twin_version}",
                                                          hardware_id=self.info.robot, values=values)
        diag = self._encode(T[DIAGNOSTICS](header=self._header(e.t), status=[status]), DIAGNOSTICS)
        return [("/armtwin/estimate", self._encode(msg, JOINT_STATE), ns), ("/diagnostics", diag, ns)]

    def tf(self, t: float, links) -> bytes:
        T = self.T
        transforms = []
        for child, parent in self.info.parents.items():
            if child not in links or parent not in links:
                continue
            xyz, quat = relative_pose(links[parent], links[child])
            transforms.append(T["geometry_msgs/msg/TransformStamped"](
                header=self._header(t, parent), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                                                               w=float(quat[3])))))
        return self._encode(T[TF_MESSAGE](transforms=transforms), TF_MESSAGE)

    def diagnostics(self, s: Sample) -> bytes:
        T = self.T
        KV = T["diagnostic_msgs/msg/KeyValue"]
        bad_feedback = (not s.valid) or any(f in s.flags for f in ("stale", "non-finite", "outside-limits"))
        level = 2 if s.collision else (1 if bad_feedback or s.flags else 0)
        text = ("COLLISION " + ", ".join(f"{a}-{b}" for a, b in s.contacts)).strip() if s.collision else \
            ("clear" if not s.flags else "clear; " + ",".join(s.flags))
        values: list[Any] = [KV(key="seq", value=str(int(s.seq))), KV(key="valid", value=str(bool(s.valid)).lower()),
                  KV(key="age_s", value=f"{s.age:.6f}"), KV(key="collision", value=str(bool(s.collision)).lower()),
                  KV(key="flags", value=",".join(s.flags)),
                  KV(key="contacts", value=",".join(f"{a}-{b}" for a, b in s.contacts))]
        status = T["diagnostic_msgs/msg/DiagnosticStatus"](level=level, name="armtwin/twin", message=text,
                                                          hardware_id=self.info.robot, values=values)
        return self._encode(T[DIAGNOSTICS](header=self._header(s.t), status=[status]), DIAGNOSTICS)

    def scene_update(self, t: float) -> bytes:
        """The scene's obstacles (and the table) as one SceneUpdate in the root link's frame."""
        T = self.T
        F = "foxglove_msgs/msg/"
        scene = self.info.scene
        entities = []
        color = T[F + "Color"](r=_OBSTACLE_RGBA[0], g=_OBSTACLE_RGBA[1], b=_OBSTACLE_RGBA[2], a=_OBSTACLE_RGBA[3])

        def vec(x, y, z):
            return T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

        def entity(ident, **prims):
            kinds = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
            return T[F + "SceneEntity"](
                timestamp=_stamp(T, t), frame_id=self.info.root, id=ident,
                lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=True,
                metadata=[T[F + "KeyValuePair"](key="name", value=ident)],
                **{k: prims.get(k, []) for k in kinds})

        for ob in getattr(scene, "obstacles", ()) or ():
            pose = self._pose(ob.position, rpy_quat(ob.rpy))
            if ob.shape == "box":
                sx, sy, sz = ob.size
                entities.append(entity(ob.name, cubes=[T[F + "CubePrimitive"](pose=pose, size=vec(sx, sy, sz),
                                                                               color=color)]))
            elif ob.shape == "sphere":
                d = 2 * ob.radius
                entities.append(entity(ob.name, spheres=[T[F + "SpherePrimitive"](pose=pose, size=vec(d, d, d),
                                                                                  color=color)]))
            elif ob.shape == "cylinder":
                d = 2 * ob.radius
                entities.append(entity(ob.name, cylinders=[T[F + "CylinderPrimitive"](
                    pose=pose, size=vec(d, d, ob.length), bottom_scale=1.0, top_scale=1.0, color=color)]))
            elif ob.shape == "mesh":
                vertices, faces = ob.load_mesh()
                points: list[Any] = [T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in vertices]
                entities.append(entity(ob.name, triangles=[T[F + "TriangleListPrimitive"](
                    pose=pose, points=points, color=color, colors=[],
                    indices=np.asarray(faces, dtype=np.uint32).reshape(-1))]))
        ground_z = getattr(scene, "ground_z", None)
        if ground_z is not None:
            g = T[F + "Color"](r=_GROUND_RGBA[0], g=_GROUND_RGBA[1], b=_GROUND_RGBA[2], a=_GROUND_RGBA[3])
            entities.append(entity("table", cubes=[T[F + "CubePrimitive"](
                pose=self._pose((0.0, 0.0, ground_z - 0.005)), size=vec(3.0, 3.0, 0.01), color=g)]))
        msg = T[F + "SceneUpdate"](deletions=[], entities=entities)
        return self._encode(msg, SCENE_UPDATE)


def rpy_quat(rpy) -> np.ndarray:
    """The quaternion (x, y, z, w) of URDF roll, pitch, yaw (fixed axes x, y, z)."""
    r, p, y = (float(v) / 2 for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])
