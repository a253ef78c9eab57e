"""What a robot family is: the description every part of armtwin asks a family for.

A family is one module (``urdf/families/rrr.py``, ``rrp.py``) that builds one :class:`Family`:
its parameters and joint layout, the URDF skeleton (joint origins and link primitives that follow
the lengths), the symbolic forward kinematics, the paper's per-point equations, the quantity a
measurement file must agree on, the home pose, the default scene, demo defaults and the render
camera. The serial chain is ``base_link -joint1- link1 ... -jointN- linkN -tcp_joint- tcp`` (the
shipped families have three movable joints, base to tip); ``docs/kinematics.md`` gives the formulas.
:meth:`armtwin.urdf.RobotModel.from_params` turns a parameter set of any family into the numeric
model the rest of armtwin computes with.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Mapping, cast

import numpy as np

from armtwin.errors import ArmtwinError

from ..shapes import Shape

JOINT_NAMES = ("joint1", "joint2", "joint3")
LINK_NAMES = ("base_link", "link1", "link2", "link3", "tcp")

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class PerPoint:
    """The paper's per-point recipe (eqs. 5 and 8): parameter ``isolated`` (an index into
    ``param_names``) comes from one coordinate combination ``coef(q) @ (tcp - c(q))``, then the
    others from a 3 x 3 solve over ``rows`` (0/1/2 = the pose's x/y/z, ``"zero"`` = the all-zero
    pose's TCP_x measurement)."""

    isolated: int
    coef: Callable[[np.ndarray], np.ndarray]
    rows: tuple[int | str, int | str, int | str]


@dataclass(frozen=True)
class Invariant:
    """A pose-independent quantity every row of a measurement file must agree on (rrr: o1,
    rrp: l4): ``fn(q (N, 3), tcp (N, 3)) -> (N,)``, described as ``what``; ``column`` is the CSV
    column a disagreement is reported in."""

    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    what: str
    column: str


@dataclass(frozen=True)
class DemoDefaults:
    """What ``armtwin demo`` does for this family unless told otherwise: the initial twin's
    length errors (m), the pick/place ``targets`` (m, base frame) and the grid ``bins``."""

    deviation: Mapping[str, float]
    targets: tuple[Vec3, ...]
    bins: tuple[int, int, int]


#: m: the goal radius and held sphere of a family without task defaults (``Family.tasks``)
TASK_TOLERANCE_M, TASK_HELD_RADIUS_M = 0.03, 0.02


@dataclass(frozen=True)
class TaskDefaults:
    """The Gymnasium tasks' defaults for this family: Reach's ``goal``, PickPlace's ``pick`` and
    ``place`` points (m, base frame, reachable in the family's default scene), the target regions'
    ``tolerance`` (m) and the held sphere's ``held_radius`` (m)."""

    goal: Vec3
    pick: Vec3
    place: Vec3
    tolerance: float
    held_radius: float


@dataclass(frozen=True, eq=False)
class Family:
    """A kinematic family (see the module docstring).

    ``tcp_expr`` is the base2tcp position as a sympy column vector in ``q_symbols`` and
    ``p_symbols``; ``fk`` is its vectorised numpy form (lambdified). Both are built on first
    use, so importing armtwin does not import sympy.
    """

    name: str
    description: str
    param_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    joint_axes: tuple[Vec3, ...]
    #: ``expr_fn(q1, q2, q3, *params) -> [x, y, z]`` in sympy terms
    expr_fn: Callable[..., Any]
    #: ``origins_fn(lengths) -> {joint name: (x, y, z)}``: the only place the lengths appear in the
    #: URDF (joint1..joint3 and tcp_joint, each in its parent link's frame)
    origins_fn: Callable[[Mapping[str, float]], dict[str, Vec3]]
    #: ``shapes_fn(lengths, geometry) -> {link name: Shape}``: every link's primitive, following the lengths
    shapes_fn: Callable[[Mapping[str, float], Mapping[str, Any]], dict[str, Shape]]
    #: ``camera_fn(lengths) -> {target, distance, yaw, pitch}`` framing the arm's reach
    camera_fn: Callable[[Mapping[str, float]], dict]
    #: parameters that may be zero or negative (offsets); all others must be > 0
    signed_params: frozenset[str] = frozenset()
    #: the home joint state (before clipping into a parameter set's limits)
    home: tuple[float, ...] = (0.0, 0.0, 0.0)
    #: the built-in scene ``"default"`` resolves to
    default_scene: str = "none"
    per_point: PerPoint | None = None
    invariant: Invariant | None = None
    demo: DemoDefaults | None = None
    tasks: TaskDefaults | None = None
    #: the paper's Table 1 average deviations for this family's robot (``explain`` compares), if any
    paper_deviation: str | None = None
    #: the joints' URDF names, base to tip (left at the default, ``joint1 .. jointN`` for N joints)
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)

    def __post_init__(self) -> None:
        # sizes follow the joint types: a family of N != 3 joints that names none gets joint1..jointN
        # and an all-zero home (never three names for four joints, which once dropped joint 4)
        n = len(self.joint_types)
        if self.joint_names is JOINT_NAMES and n != len(JOINT_NAMES):
            object.__setattr__(self, "joint_names", tuple(f"joint{j + 1}" for j in range(n)))
        if self.home == (0.0, 0.0, 0.0) and n != 3:
            object.__setattr__(self, "home", (0.0,) * n)

    @property
    def link_names(self) -> tuple[str, ...]:
        """The URDF's links, base to tip: ``base_link, link1 .. linkN, tcp``."""
        return ("base_link", *(f"link{j + 1}" for j in range(self.n_joints)), "tcp")

    @cached_property
    def q_symbols(self) -> tuple:
        import sympy as sp

        return tuple(sp.symbols(" ".join(f"q{j + 1}" for j in range(self.n_joints)), real=True, seq=True))

    @cached_property
    def p_symbols(self) -> tuple:
        import sympy as sp

        return tuple(sp.symbols(" ".join(self.param_names), real=True))

    @cached_property
    def tcp_expr(self):
        """sympy Matrix (3, 1): the base2tcp position."""
        import sympy as sp

        return sp.Matrix(self.expr_fn(*self.q_symbols, *self.p_symbols))

    @cached_property
    def _fk(self) -> Callable:
        import sympy as sp

        return sp.lambdify((*self.q_symbols, *self.p_symbols), list(cast(Any, self.tcp_expr)), modules="numpy", cse=True)

    @property
    def n_joints(self) -> int:
        return len(self.joint_types)

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    def home_pose(self) -> np.ndarray:
        """The family's home joint state (before clipping into a parameter set's limits)."""
        return np.asarray(self.home, dtype=float)

    def joint_unit(self, j: int) -> str:
        """'rad' for a revolute joint, 'm' for a prismatic one."""
        return "m" if self.joint_types[j] == "prismatic" else "rad"

    def joint_origins(self, lengths: Mapping[str, float]) -> dict[str, Vec3]:
        """Joint origin translations (parent frame) for ``lengths``."""
        return {k: tuple(float(v) for v in xyz) for k, xyz in self.origins_fn(lengths).items()}  # type: ignore[misc]

    def link_shapes(self, lengths: Mapping[str, float], geometry: Mapping[str, Any]) -> dict[str, Shape]:
        """The collision (and visual) primitive of every link, in that link's frame."""
        return self.shapes_fn(lengths, geometry)

    @property
    def task_tolerance(self) -> float:
        """The radius (m) of a goal region when none is given: the family's task default
        (``tasks.tolerance``), else :data:`TASK_TOLERANCE_M`."""
        return TASK_TOLERANCE_M if self.tasks is None else float(self.tasks.tolerance)

    @property
    def task_held_radius(self) -> float:
        """The radius (m) of the sphere a task carries when none is given: ``tasks.held_radius``,
        else :data:`TASK_HELD_RADIUS_M`."""
        return TASK_HELD_RADIUS_M if self.tasks is None else float(self.tasks.held_radius)

    def camera(self, lengths: Mapping[str, float]) -> dict:
        """A three-quarter view (target, distance, yaw, pitch) that frames the arm's reach."""
        return dict(self.camera_fn(lengths))

    def fk(self, q, p) -> np.ndarray:
        """base2tcp position for joint states ``q`` (..., 3) and lengths ``p`` (4,) or (..., 4)."""
        q = np.asarray(q, dtype=float)
        p = np.asarray(p, dtype=float)
        if q.shape[-1:] != (self.n_joints,):
            raise ArmtwinError(
                f"{self.name}: expected joint states with {self.n_joints} values; got shape {q.shape}"
            )
        if p.shape[-1:] != (self.n_params,):
            raise ArmtwinError(
                f"{self.name}: expected {self.n_params} parameters {self.param_names}; got shape {p.shape}"
            )
        shape = np.broadcast_shapes(q.shape[:-1], p.shape[:-1])
        qb = np.broadcast_to(q, shape + (self.n_joints,))
        pb = np.broadcast_to(p, shape + (self.n_params,))
        cols = self._fk(*np.moveaxis(qb, -1, 0), *np.moveaxis(pb, -1, 0))
        return np.stack([np.broadcast_to(np.asarray(c, dtype=float), shape) for c in cols], axis=-1)
