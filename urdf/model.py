"""The kinematic robot model: a description apart from any workspace (pinocchio's idea).

A :class:`RobotModel` holds a robot's tree of links and joints and the serial chain armtwin
drives in it: the movable joints from a ``base`` link to a ``tip`` link, base to tip. Every size
is a property of the model (``nq``, ``joint_names``, ``lower``...), never a constant. It comes
from a family parameter set (:meth:`RobotModel.from_params`) or from any URDF
(:meth:`RobotModel.from_urdf`, :mod:`armtwin.urdf.urdf_import`), and answers in numpy, vectorised
over joint states ``Q (..., nq)``:

- :meth:`~RobotModel.fk` the base2tip transforms (..., 4, 4), :meth:`~RobotModel.tcp` their
  positions, :meth:`~RobotModel.frames` the base2link transform of every link (..., L, 4, 4),
  :meth:`~RobotModel.jacobian` the tip position's Jacobian (..., 3, nq), analytic;
- named model quantities (robot_calibration's offsets): ``JOINT.origin.x|y|z`` (an origin
  translation of a joint on the chain, m) and ``JOINT.offset`` (a movable joint's zero offset:
  its true value is the commanded one plus the offset), read by :meth:`~RobotModel.parameter`
  and replaced by :meth:`~RobotModel.with_parameters`.

Chain selection: ``base`` defaults to the root link; ``tip`` to the only leaf reached through
movable joints (several: one error listing them). Movable joints off the chain (fingers, the
links past a chosen tip) are held at 0 clipped into their limits (:attr:`~RobotModel.held`,
:attr:`~RobotModel.notes` says so); every link off the chain then rides rigidly on a chain link
(:attr:`~RobotModel.mounts`). Fixed joints on the chain fold into the origins of the movable
ones for speed, and their child links keep their frames in :meth:`~RobotModel.frames`. A
continuous joint's range is one turn, [-pi, pi] (:attr:`~RobotModel.lower`/``upper``), while
:meth:`~RobotModel.check_q` accepts any finite value for it. The structure is validated here
(one root, joints naming existing links, unique names, finite numbers, lower < upper): every
problem is one :class:`~armtwin.errors.ArmtwinError` naming the element.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from armtwin.errors import ArmtwinError

from .chain_select import ChainLayout, check_tree, select_chain
from .fk_kernels import aos_points, aos_rotations, mat_const, mat_mat, mat_vec_const, rotation_entries
from .transforms import rpy_from_matrix, transform

if TYPE_CHECKING:
    from .params import ParameterSet

__all__ = ["AXES", "Geometry", "JOINT_TYPES", "Joint", "Link", "MOVABLE_TYPES", "RobotModel"]

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
#: the components of an origin translation, as model quantities name them
AXES = ("x", "y", "z")


@dataclass(frozen=True, eq=False)
class Joint:
    """A URDF joint: ``origin`` (4, 4) maps the child link's frame (at zero) into the parent's;
    ``axis`` is a unit vector in that frame. Limits in rad or m (a continuous joint has none: its
    ``lower``/``upper`` are -inf/inf); ``velocity`` rad/s or m/s (inf: not given); ``offset`` is the
    zero offset (true value = commanded + offset)."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray = field(default_factory=lambda: np.eye(4))
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf
    effort: float = math.inf
    offset: float = 0.0
    #: the joint this one mimics (URDF ``<mimic>``), if any
    mimic: str | None = None

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE_TYPES

    @property
    def xyz(self) -> tuple[float, float, float]:
        """The origin's translation (m, parent frame)."""
        return (float(self.origin[0, 3]), float(self.origin[1, 3]), float(self.origin[2, 3]))

    @property
    def rpy(self) -> tuple[float, float, float]:
        """The origin's roll, pitch, yaw (rad)."""
        return rpy_from_matrix(self.origin[:3, :3])

    @property
    def unit(self) -> str:
        """'m' for a prismatic joint, 'rad' otherwise."""
        return "m" if self.type == "prismatic" else "rad"

    def held_value(self) -> float:
        """Where the joint is held off the chain: 0 clipped into its limits."""
        return 0.0 if not self.movable else float(min(max(0.0, self.lower), self.upper))


@dataclass(frozen=True)
class Geometry:
    """A collision or visual element of a link, in the link's frame: ``kind`` 'box' (``dims`` =
    size x, y, z), 'cylinder' (radius, length along local z), 'sphere' (radius,) or 'mesh'
    (``filename`` as written in the URDF, ``mesh`` the resolved file, ``scale`` per axis)."""

    kind: str
    dims: tuple[float, ...] = ()
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    filename: str | None = None
    mesh: Path | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def origin(self) -> np.ndarray:
        """The element's pose (4, 4) in its link's frame."""
        return transform(self.xyz, self.rpy)


@dataclass(frozen=True)
class Link:
    """A link: its name, collision and visual elements."""

    name: str
    collisions: tuple[Geometry, ...] = ()
    visuals: tuple[Geometry, ...] = ()


def _rodrigues_parts(A: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A K`` and ``A K^2`` for the cross-product matrix K of ``axis``: A R(t) = A + sin t AK + (1 - cos t) AK2."""
    k = axis
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return A @ K, A @ K @ K


@dataclass
class _Walk:
    """The frames along the chain for a batch of joint states (kernels' layout; None: the base)."""

    shape: tuple[int, ...]
    R: list[np.ndarray | None]
    p: list[np.ndarray | None]
    z: list[np.ndarray]
    o: list[np.ndarray]


class RobotModel:
    """A kinematic model: links, joints, the chain ``base`` -> ``tip`` and its numeric FK (see the
    module docstring). Immutable: :meth:`with_parameters` returns a new model."""

    def __init__(self, name: str, links: Sequence[Link], joints: Sequence[Joint], *, base: str | None = None,
                 tip: str | None = None, source: str | Path | None = None) -> None:
        self.name = str(name)
        self.source: Path | None = None if source is None else Path(source)
        where = str(source) if source is not None else f"robot {self.name!r}"
        self.where = where
        check_tree(links, joints, where)
        self.all_links: tuple[Link, ...] = tuple(links)
        self.all_joints: tuple[Joint, ...] = tuple(joints)
        layout: ChainLayout = select_chain(self.all_links, self.all_joints, base, tip, where)
        self.root: str = layout.root
        self.base: str = layout.base
        self.tip: str = layout.tip
        by_name = {j.name: j for j in self.all_joints}
        #: every joint on the chain, fixed ones included, base to tip
        self.chain: tuple[Joint, ...] = tuple(by_name[n] for n in layout.chain_joints)
        #: the movable joints of the chain, base to tip (the joint vector's order)
        self.joints: tuple[Joint, ...] = tuple(j for j in self.chain if j.movable)
        #: movable joints off the chain -> the value they are held at (0 clipped into the limits)
        self.held: dict[str, float] = {j.name: j.held_value() for j in self.all_joints
                                       if j.movable and j.name not in layout.chain_joints}
        #: the chain's links, base to tip
        self.chain_links: tuple[str, ...] = layout.chain_links
        self._build_kinematics(layout)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_params(cls, ps: "ParameterSet") -> "RobotModel":
        """The model of a family parameter set: links ``family.link_names``, joints
        ``family.joint_names`` and ``tcp_joint`` with the family's origins, axes, types and
        primitives, the set's limits. ArmtwinError if the family does not describe every joint."""
        from .family_model import family_links_joints

        links, joints = family_links_joints(ps)
        return cls(ps.name, links, joints, base=links[0].name, tip=links[-1].name)

    @classmethod
    def from_urdf(cls, path: str | Path, *, base: str | None = None, tip: str | None = None) -> "RobotModel":
        """The model of a URDF file (see :func:`armtwin.urdf.urdf_import.load_urdf`)."""
        from .urdf_import import load_urdf

        return load_urdf(path, base=base, tip=tip)

    def _build_kinematics(self, layout: ChainLayout) -> None:
        n = len(self.joints)
        self._A = np.zeros((n, 4, 4))           # fixed transform before each movable joint
        self._w = np.zeros((n, 3))              # A_R @ axis: the joint axis in the frame before it
        self._AK = np.zeros((n, 3, 3))
        self._AK2 = np.zeros((n, 3, 3))
        self._prismatic = np.array([j.type == "prismatic" for j in self.joints], dtype=bool)
        self._offset = np.array([j.offset for j in self.joints], dtype=float)
        # frames of the chain's links: (mount = index of the movable joint they follow, -1 = base; offset)
        mount_of: dict[str, tuple[int, np.ndarray]] = {self.base: (-1, np.eye(4))}
        cur, k = np.eye(4), -1
        for j in self.chain:
            if j.movable:
                k += 1
                A = cur @ j.origin
                self._A[k] = A
                self._w[k] = A[:3, :3] @ j.axis
                self._AK[k], self._AK2[k] = _rodrigues_parts(A[:3, :3], j.axis)
                cur = np.eye(4)
                mount_of[j.child] = (k, np.eye(4))
            else:
                cur = cur @ j.origin
                mount_of[j.child] = (k, cur.copy())
        self._T_tip = mount_of[self.tip][1]
        # every other link rides on its nearest chain ancestor (held joints at their values)
        zero = self._root_transforms()
        self.mounts: dict[str, str] = {}
        names = list(self.chain_links) + [lk.name for lk in self.all_links if lk.name not in mount_of]
        idx, offs = [], []
        for name in names:
            if name in mount_of:
                k_m, off = mount_of[name]
            else:
                host = layout.host[name]
                self.mounts[name] = host
                k_m, host_off = mount_of[host]
                off = host_off @ np.linalg.inv(zero[host]) @ zero[name]
            idx.append(k_m)
            offs.append(off)
        #: every link of the description: the chain's first (base to tip), then the others
        self.link_names: tuple[str, ...] = tuple(names)
        self._mount_index = np.array(idx, dtype=int)
        self._mount_offset = np.array(offs)
        #: the base's pose in the root link's frame (constant: nothing on the chain moves it)
        self.root2base: np.ndarray = zero[self.base]

    def _root_transforms(self) -> dict[str, np.ndarray]:
        """root2link of every link with the chain at zero and held joints at their values."""
        children: dict[str, list[Joint]] = {}
        for j in self.all_joints:
            children.setdefault(j.parent, []).append(j)
        out = {self.root: np.eye(4)}
        stack = [self.root]
        while stack:
            parent = stack.pop()
            for j in children.get(parent, []):
                q = self.held.get(j.name, 0.0) + (j.offset if j.movable else 0.0)
                out[j.child] = out[parent] @ j.origin @ _motion(j, q)
                stack.append(j.child)
        return out

    # ------------------------------------------------------------------ sizes and limits
    @property
    def nq(self) -> int:
        """The number of joints armtwin drives (the movable joints of the chain)."""
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def joint_types(self) -> tuple[str, ...]:
        return tuple(j.type for j in self.joints)

    @property
    def axes(self) -> np.ndarray:
        """(nq, 3) unit joint axes, each in its joint's frame."""
        return np.array([j.axis for j in self.joints]).reshape(self.nq, 3)

    @property
    def continuous(self) -> np.ndarray:
        """(nq,) bool: continuous joints (no position limits)."""
        return np.array([j.type == "continuous" for j in self.joints], dtype=bool)

    @property
    def lower(self) -> np.ndarray:
        """(nq,) lower limits (rad or m; -pi for a continuous joint)."""
        return np.array([-math.pi if j.type == "continuous" else j.lower for j in self.joints], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        """(nq,) upper limits (rad or m; pi for a continuous joint)."""
        return np.array([math.pi if j.type == "continuous" else j.upper for j in self.joints], dtype=float)

    @property
    def velocity(self) -> np.ndarray:
        """(nq,) velocity limits (rad/s or m/s; inf where the URDF gives none)."""
        return np.array([j.velocity for j in self.joints], dtype=float)

    @property
    def effort(self) -> np.ndarray:
        """(nq,) effort limits (N m or N; inf where the URDF gives none)."""
        return np.array([j.effort for j in self.joints], dtype=float)

    @property
    def units(self) -> tuple[str, ...]:
        """Per joint 'rad' or 'm'."""
        return tuple(j.unit for j in self.joints)

    @property
    def notes(self) -> list[str]:
        """Lines a command prints about the chain: the joints held off it."""
        chain = f"{self.base} -> {self.tip}"
        by_name = {j.name: j for j in self.all_joints}
        return [f"joint {n!r} ({by_name[n].type}) is off the chain {chain}: held at {v:g} {by_name[n].unit}"
                for n, v in self.held.items()]

    def link(self, name: str) -> Link:
        """The link called ``name`` (ArmtwinError naming the links otherwise)."""
        for lk in self.all_links:
            if lk.name == name:
                return lk
        raise ArmtwinError(f"{self.where}: no link named {name!r}; expected one of {', '.join(self.link_names)}")

    def joint(self, name: str) -> Joint:
        """The joint called ``name`` (anywhere in the description)."""
        for j in self.all_joints:
            if j.name == name:
                return j
        raise ArmtwinError(f"{self.where}: no joint named {name!r}; expected one of "
                           f"{', '.join(j.name for j in self.all_joints)}")

    def check_q(self, q: object, what: str = "joint state") -> np.ndarray:
        """``q`` as a float array (nq,), or ArmtwinError when malformed, not finite or outside the limits."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (self.nq,):
            raise ArmtwinError(f"{what} must be {self.nq} numbers ({', '.join(self.joint_names)}); got {q!r}")
        if not np.all(np.isfinite(arr)):
            raise ArmtwinError(f"{what} must be finite; got {arr.tolist()}")
        ok = self.within_limits(arr)
        if not ok:
            j = int(np.flatnonzero(~self._inside(arr))[0])
            jt = self.joints[j]
            raise ArmtwinError(f"{what}: {jt.name} = {arr[j]:.6g} {jt.unit} is outside {self.name}'s limits "
                               f"[{jt.lower:.6g}, {jt.upper:.6g}] {jt.unit}")
        return arr

    def _inside(self, Q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        lo = np.where(self.continuous, -np.inf, self.lower)
        hi = np.where(self.continuous, np.inf, self.upper)
        return (Q >= lo - tol) & (Q <= hi + tol)

    def within_limits(self, Q: object, tol: float = 1e-9) -> np.ndarray | bool:
        """Boolean mask over the leading axes of ``Q`` (..., nq): inside the joint limits."""
        arr = np.asarray(Q, dtype=float)
        out = np.all(self._inside(arr, tol), axis=-1)
        return bool(out) if out.ndim == 0 else out

    def configuration(self, q: object) -> dict[str, float]:
        """Every movable joint of the description -> its value for chain state ``q`` (nq,): the
        chain's from ``q``, the held ones at their holds (what a simulator loading the whole URDF sets)."""
        arr = np.asarray(q, dtype=float).reshape(self.nq)
        out = {n: float(v) for n, v in zip(self.joint_names, arr)}
        out.update(self.held)
        return out

    # ------------------------------------------------------------------ kinematics
    def _as_q(self, Q: object) -> np.ndarray:
        arr = np.asarray(Q, dtype=float)
        if arr.shape[-1:] != (self.nq,):
            raise ArmtwinError(f"{self.name}: expected joint states with {self.nq} values "
                               f"({', '.join(self.joint_names)}); got shape {arr.shape}")
        return arr

    def _walk(self, Q: np.ndarray) -> _Walk:
        """The frames after each movable joint (entry 0: the base) and each joint's axis and origin
        in the base frame, in the kernels' layout (:mod:`armtwin.urdf.fk_kernels`)."""
        shape = Q.shape[:-1]
        theta = np.moveaxis(Q + self._offset, -1, 0)
        R: np.ndarray | None = None
        p: np.ndarray | None = None
        walk = _Walk(shape, [R], [p], [], [])
        for k in range(self.nq):
            A = self._A[k]
            o = mat_vec_const(R, A[:3, 3], p, shape)
            z = mat_vec_const(R, self._w[k], None, shape)
            t = theta[k]
            if self._prismatic[k]:
                p = o + t * z
                R = mat_const(R, A[:3, :3], shape)
            else:
                p = o
                R = mat_mat(R, rotation_entries(A[:3, :3], self._AK[k], self._AK2[k], np.sin(t), 1.0 - np.cos(t)))
            walk.R.append(R)
            walk.p.append(p)
            walk.z.append(z)
            walk.o.append(o)
        return walk

    def _frame(self, walk: _Walk, k: int, off: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (3, 3, *shape), p (3, *shape)) of the frame ``off`` after movable joint ``k`` (-1: the base)."""
        R, p = walk.R[k + 1], walk.p[k + 1]
        if R is not None and p is not None and np.array_equal(off, np.eye(4)):
            return R, p
        return mat_const(R, off[:3, :3], walk.shape), mat_vec_const(R, off[:3, 3], p, walk.shape)

    def fk(self, Q: object) -> np.ndarray:
        """base2tip transforms (..., 4, 4) for joint states ``Q`` (..., nq)."""
        Q = self._as_q(Q)
        walk = self._walk(Q)
        R, p = self._frame(walk, self.nq - 1, self._T_tip)
        return _pack(aos_rotations(R), aos_points(p))

    def tcp(self, Q: object) -> np.ndarray:
        """base2tip positions (..., 3) (m)."""
        Q = self._as_q(Q)
        walk = self._walk(Q)
        return aos_points(mat_vec_const(walk.R[-1], self._T_tip[:3, 3], walk.p[-1], walk.shape))

    def frames(self, Q: object) -> np.ndarray:
        """base2link transforms (..., L, 4, 4) of every link, in :attr:`link_names` order."""
        Q = self._as_q(Q)
        walk = self._walk(Q)
        out = np.zeros(walk.shape + (len(self.link_names), 4, 4))
        for m, (k, off) in enumerate(zip(self._mount_index, self._mount_offset)):
            R, p = self._frame(walk, int(k), off)
            out[..., m, :3, :3] = aos_rotations(R)
            out[..., m, :3, 3] = aos_points(p)
        out[..., 3, 3] = 1.0
        return out

    def link_frame(self, Q: object, link: str) -> np.ndarray:
        """base2link transforms (..., 4, 4) of one link."""
        if link not in self.link_names:
            self.link(link)                                                  # raises naming the links
        Q = self._as_q(Q)
        m = self.link_names.index(link)
        R, p = self._frame(self._walk(Q), int(self._mount_index[m]), self._mount_offset[m])
        return _pack(aos_rotations(R), aos_points(p))

    def jacobian(self, Q: object) -> np.ndarray:
        """d tcp / d q (..., 3, nq): ``z_k x (p_tip - o_k)`` for a revolute joint, ``z_k`` for a
        prismatic one (``z_k``, ``o_k``: the joint's axis and origin in the base frame)."""
        Q = self._as_q(Q)
        walk = self._walk(Q)
        tip = mat_vec_const(walk.R[-1], self._T_tip[:3, 3], walk.p[-1], walk.shape)
        J = np.empty(walk.shape + (3, self.nq))
        for k in range(self.nq):
            z = walk.z[k]
            if self._prismatic[k]:
                J[..., :, k] = aos_points(z)
                continue
            d = tip - walk.o[k]
            J[..., 0, k] = z[1] * d[2] - z[2] * d[1]
            J[..., 1, k] = z[2] * d[0] - z[0] * d[2]
            J[..., 2, k] = z[0] * d[1] - z[1] * d[0]
        return J

    # ------------------------------------------------------------------ named quantities
    def parameter_names(self, *, offsets: bool = True) -> tuple[str, ...]:
        """The default calibration set: every origin translation component of the chain's joints
        (``JOINT.origin.x``...), then (``offsets``) every movable joint's ``JOINT.offset``."""
        names = [f"{j.name}.origin.{a}" for j in self.chain for a in AXES]
        if offsets:
            names += [f"{j.name}.offset" for j in self.joints]
        return tuple(names)

    def quantity(self, name: str) -> tuple[Joint, int | None]:
        """What a named quantity names: (the chain joint, origin component 0..2 for x, y, z), or
        (the movable chain joint, None) for ``JOINT.offset``; ArmtwinError for any other name."""
        by_name = {j.name: j for j in self.chain}
        if name.endswith(".offset"):
            j = by_name.get(name[: -len(".offset")])
            if j is not None and j.movable:
                return j, None
        elif len(name) > 9 and name[-9:-1] == ".origin." and name[-1] in AXES:
            j = by_name.get(name[:-9])
            if j is not None:
                return j, AXES.index(name[-1])
        raise ArmtwinError(f"unknown model quantity {name!r} of {self.name}; expected JOINT.origin.x|y|z for a joint "
                           f"of the chain ({', '.join(j.name for j in self.chain)}) or JOINT.offset for a movable "
                           f"one ({', '.join(self.joint_names)})")

    def parameter(self, name: str) -> float:
        """The value of a named model quantity (m, or rad / m for an offset)."""
        j, i = self.quantity(name)
        return float(j.offset) if i is None else float(j.origin[i, 3])

    def parameters(self, names: Sequence[str] | None = None) -> dict[str, float]:
        """Named quantities -> values (default: :meth:`parameter_names`)."""
        return {n: self.parameter(n) for n in (self.parameter_names() if names is None else names)}

    def with_parameters(self, values: Mapping[str, float]) -> "RobotModel":
        """A copy with named quantities replaced (absolute values), everything else kept."""
        changed: dict[str, Joint] = {}
        for name, value in values.items():
            v = float(value)
            if not math.isfinite(v):
                raise ArmtwinError(f"{name} must be finite; got {value!r}")
            j, i = self.quantity(name)
            j = changed.get(j.name, j)
            if i is None:
                j = replace(j, offset=v)
            else:
                origin = j.origin.copy()
                origin[i, 3] = v
                j = replace(j, origin=origin)
            changed[j.name] = j
        joints = [changed.get(j.name, j) for j in self.all_joints]
        return RobotModel(self.name, self.all_links, joints, base=self.base, tip=self.tip, source=self.source)

    def with_chain(self, *, base: str | None = None, tip: str | None = None) -> "RobotModel":
        """The same description with another chain (None: this model's base / tip)."""
        return RobotModel(self.name, self.all_links, self.all_joints, base=base or self.base, tip=tip or self.tip,
                          source=self.source)

    def __repr__(self) -> str:
        return (f"RobotModel({self.name!r}, nq={self.nq}, joints={list(self.joint_names)}, base={self.base!r}, "
                f"tip={self.tip!r})")


def _motion(j: Joint, q: float) -> np.ndarray:
    """The joint's motion (4, 4) at value ``q``."""
    T = np.eye(4)
    if j.type == "prismatic":
        T[:3, 3] = j.axis * q
    elif j.movable:
        from .transforms import axis_rotation

        T[:3, :3] = axis_rotation(j.axis, q)
    return T


def _pack(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T
