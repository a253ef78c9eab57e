"""A robot from any URDF, beside the family parameter sets: one interface for what is not
family-specific.

armtwin's ``ROBOT`` is one of two kinds:

- a :class:`~armtwin.urdf.params.ParameterSet` (``kind == "family"``): a robot family plus its
  lengths; it has the family's features (lengths, the paper's per-point method, demo and task
  defaults, the family's default scene and camera);
- a :class:`UrdfRobot` (``kind == "urdf"``): the serial chain ``base -> tip`` of any URDF file
  (:func:`armtwin.urdf.load_urdf`), with velocity limits, an optional tracking tolerance, the
  real <-> model joint mapping and a home pose.

Both answer ``name``, ``model()`` (the :class:`~armtwin.urdf.RobotModel`), ``nq``,
``joint_names``, ``joint_types``, ``units``, ``lower``/``upper``/``velocity``/``effort``,
``tracking``, ``mapping_scale``/``mapping_offset``, ``home``, ``default_scene``, ``urdf()`` /
``urdf_hash()``, ``check_q``, ``within_limits``, ``tcp`` and ``to_toml()``. Code that needs a
family feature asks :func:`require_family`, which names what is missing for a URDF robot.

A URDF robot is also described by a small TOML file (what :meth:`UrdfRobot.to_toml` writes and
``load_robot`` reads back; relative paths resolve against the TOML's folder)::

    name = "my-arm"
    urdf = "my_arm.urdf"
    base = "base_link"          # optional: the chain (defaults as in load_urdf)
    tip = "tool0"
    home = [0, 0.3, 0, 0]       # optional: default all joints at 0 clipped into the limits
    [limits]                    # optional, per chain joint
    velocity = [1, 1, 1, 1]     # rad/s or m/s (default: the URDF's, else 1 rad/s / 0.1 m/s)
    tracking = [0.05, ...]      # largest |measured - commanded| per joint
    [mapping]                   # optional: q_model = scale * q_real + offset
    scale = [1, 1, 1, 1]
    offset = [0, 0, 0, 0]
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Union

import numpy as np

from armtwin.errors import ArmtwinError

from .toml_fields import need_keys, need_table, read_str, read_text, read_vec, toml_list, toml_str

if TYPE_CHECKING:
    from .model import RobotModel
    from .params import ParameterSet

__all__ = ["Robot", "URDF_SUFFIXES", "UrdfRobot", "family_of", "is_urdf_path", "parse_urdf_robot", "require_family"]

#: file name endings read as a URDF (anything else is a parameter-set TOML or a built-in name)
URDF_SUFFIXES = (".urdf", ".xml")
#: where a URDF gives no velocity limit: rad/s for a revolute joint, m/s for a prismatic one
DEFAULT_VELOCITY = {"rad": 1.0, "m": 0.1}
#: the goal radius and held sphere of a robot without a family's task defaults (m)
TASK_TOLERANCE_M, TASK_HELD_RADIUS_M = 0.03, 0.02
_TOP_KEYS = {"name", "description", "urdf", "base", "tip", "home", "limits", "mapping"}
#: column names of armtwin's files besides the joints (measurements, poses, mirror logs): a joint
#: may not be called like one of them
RESERVED_COLUMNS = frozenset({"x", "y", "z", "t", "sx", "sy", "sz", "seq", "valid", "age", "collision", "flags",
                              "q", "q_cmd"})
MAX_MAPPING_SCALE, MIN_MAPPING_SCALE, MAX_MAPPING_OFFSET = 1000.0, 1e-6, 10.0


def is_urdf_path(spec: object) -> bool:
    """Whether a ROBOT argument names a URDF file (by its ending)."""
    return isinstance(spec, (str, Path)) and str(spec).lower().endswith(URDF_SUFFIXES)


@dataclass(frozen=True, eq=False)
class UrdfRobot:
    """The chain of a URDF file as an armtwin robot (see the module docstring). Build one with
    :meth:`from_urdf` or ``load_robot("arm.urdf", base=..., tip=...)``."""

    name: str
    kinematics: "RobotModel"
    velocity: np.ndarray
    mapping_scale: np.ndarray
    mapping_offset: np.ndarray
    home: np.ndarray
    tracking: np.ndarray | None = None
    description: str = ""
    #: where it came from: the URDF, or the robot TOML naming it
    source: str = "<memory>"
    #: lines a command prints about defaults it filled in (velocity limits the URDF lacks)
    defaults: tuple[str, ...] = field(default=())

    kind = "urdf"
    #: a URDF robot's lengths are not uncertain as far as armtwin knows (no [uncertainty])
    uncertainty = None
    #: the scene ``"default"`` means for a URDF robot: none (no family scene)
    default_scene = "none"
    task_tolerance = TASK_TOLERANCE_M
    task_held_radius = TASK_HELD_RADIUS_M

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(cls, path: str | Path, *, base: str | None = None, tip: str | None = None,
                  name: str | None = None) -> "UrdfRobot":
        from .urdf_import import load_urdf

        return cls.from_model(load_urdf(path, base=base, tip=tip), name=name, source=str(path))

    @classmethod
    def from_model(cls, model: "RobotModel", *, name: str | None = None, source: str | None = None,
                   velocity=None, tracking=None, mapping_scale=None, mapping_offset=None, home=None,
                   description: str = "") -> "UrdfRobot":
        """A robot of ``model`` (a model from a URDF file: the twin loads that file)."""
        if model.source is None:
            raise ArmtwinError(f"{model.name}: a URDF robot needs a model loaded from a URDF file; expected "
                               "load_urdf(path)")
        n = model.nq
        if n == 0:
            raise ArmtwinError(f"{model.where}: the chain {model.base} -> {model.tip} has no movable joint; expected "
                               "a chain with at least one revolute, continuous or prismatic joint (choose --base/--tip)")
        notes = []
        if velocity is None:
            vel = model.velocity.copy()
            for j, jt in enumerate(model.joints):
                if not (math.isfinite(vel[j]) and vel[j] > 0):
                    vel[j] = DEFAULT_VELOCITY[jt.unit]
                    notes.append(f"joint {jt.name!r} has no velocity limit in the URDF: using {vel[j]:g} {jt.unit}/s")
        else:
            vel = read_vec(list(np.asarray(velocity, dtype=float)), n, "limits.velocity")
        scale = np.ones(n) if mapping_scale is None else read_vec(list(np.asarray(mapping_scale, float)), n, "mapping.scale")
        offset = np.zeros(n) if mapping_offset is None else read_vec(list(np.asarray(mapping_offset, float)), n,
                                                                      "mapping.offset")
        held = np.clip(np.zeros(n), model.lower, model.upper)
        q_home = held if home is None else read_vec(list(np.asarray(home, dtype=float)), n, "home")
        trk = None if tracking is None else read_vec(list(np.asarray(tracking, dtype=float)), n, "limits.tracking")
        robot = cls(name or model.name, model, vel, scale, offset, q_home, trk, description,
                    str(source if source is not None else model.source), tuple(notes))
        robot.validate()
        return robot

    def validate(self, where: str | None = None) -> None:
        """Every value finite and plausible (ArmtwinError naming it)."""
        src = f"{self.source} ({where})" if where else self.source
        n = self.nq
        clash = [j for j in self.joint_names if j in RESERVED_COLUMNS]
        if clash:
            raise ArmtwinError(f"{src}: the chain has a joint named {clash[0]!r}, which armtwin's files use as a column "
                               f"name ({', '.join(sorted(RESERVED_COLUMNS))}); expected other joint names (rename it "
                               "in the URDF)")
        if not isinstance(self.name, str) or not self.name or len(self.name) > 200:
            raise ArmtwinError(f"{src}: name must be a non-empty string of at most 200 characters; got {self.name!r}")
        for key, arr in (("limits.velocity", self.velocity), ("mapping.scale", self.mapping_scale),
                         ("mapping.offset", self.mapping_offset), ("home", self.home)):
            a = np.asarray(arr, dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ArmtwinError(f"{src}: {key} must be {n} finite numbers ({', '.join(self.joint_names)}); "
                                   f"got {a.tolist()}")
        if np.any(self.velocity <= 0) or np.any(self.velocity > 100.0):
            raise ArmtwinError(f"{src}: limits.velocity must be > 0 and <= 100 per joint; got {self.velocity.tolist()}")
        if self.tracking is not None and (np.any(~np.isfinite(self.tracking)) or np.any(self.tracking <= 0)):
            raise ArmtwinError(f"{src}: limits.tracking must be > 0 per joint; got {self.tracking.tolist()}")
        s = np.abs(self.mapping_scale)
        if np.any(s < MIN_MAPPING_SCALE) or np.any(s > MAX_MAPPING_SCALE):
            raise ArmtwinError(f"{src}: mapping.scale must have |scale| within [{MIN_MAPPING_SCALE:g}, "
                               f"{MAX_MAPPING_SCALE:g}] per joint; got {self.mapping_scale.tolist()}")
        if np.any(np.abs(self.mapping_offset) > MAX_MAPPING_OFFSET):
            raise ArmtwinError(f"{src}: mapping.offset must lie within [-{MAX_MAPPING_OFFSET:g}, "
                               f"{MAX_MAPPING_OFFSET:g}] per joint; got {self.mapping_offset.tolist()}")
        self.kinematics.check_q(self.home, what=f"{src}: home")

    # ------------------------------------------------------------------ the model's sizes
    def model(self) -> "RobotModel":
        """The kinematic model (the chain of the URDF)."""
        return self.kinematics

    @property
    def nq(self) -> int:
        return self.kinematics.nq

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.kinematics.joint_names

    @property
    def joint_types(self) -> tuple[str, ...]:
        return self.kinematics.joint_types

    @property
    def units(self) -> tuple[str, ...]:
        return self.kinematics.units

    def joint_unit(self, j: int) -> str:
        return self.kinematics.units[j]

    @property
    def lower(self) -> np.ndarray:
        return self.kinematics.lower

    @property
    def upper(self) -> np.ndarray:
        return self.kinematics.upper

    @property
    def effort(self) -> np.ndarray:
        return self.kinematics.effort

    @property
    def urdf_path(self) -> Path:
        """The URDF file the robot comes from."""
        assert self.kinematics.source is not None     # from_model checks it
        return self.kinematics.source

    @property
    def notes(self) -> list[str]:
        """What a command prints about the robot: joints held off the chain, defaults filled in."""
        return [*self.kinematics.notes, *self.defaults]

    # ------------------------------------------------------------------ states and FK
    def check_q(self, q: object, what: str = "joint state") -> np.ndarray:
        """``q`` as a float array (nq,), or ArmtwinError when malformed, not finite or out of limits."""
        return self.kinematics.check_q(q, what)

    def within_limits(self, q: object, tol: float = 1e-9) -> np.ndarray:
        return np.asarray(self.kinematics.within_limits(q, tol))

    def tcp(self, q: object) -> np.ndarray:
        """base2tip positions (..., 3) of joint states ``q`` (..., nq), by the model's FK."""
        return self.kinematics.tcp(q)

    def camera(self) -> dict | None:
        """No family camera: pictures fit their camera to the arm's links."""
        return None

    # ------------------------------------------------------------------ copies
    def with_uncertainty(self, uncertainty: object) -> "UrdfRobot":
        if uncertainty is not None:
            raise ArmtwinError(f"{self.name} is a URDF robot; length uncertainty belongs to a family parameter set")
        return self

    def with_mapping(self, *, offset=None, scale=None) -> "UrdfRobot":
        n = self.nq
        new = replace(self, mapping_offset=self.mapping_offset if offset is None else read_vec(list(offset), n, "mapping.offset"),
                      mapping_scale=self.mapping_scale if scale is None else read_vec(list(scale), n, "mapping.scale"))
        new.validate()
        return new

    def with_chain(self, *, base: str | None = None, tip: str | None = None) -> "UrdfRobot":
        """The same URDF with another chain (velocity, mapping and home back to their defaults
        when the joints change)."""
        model = self.kinematics.with_chain(base=base, tip=tip)
        if model.joint_names == self.joint_names:
            return replace(self, kinematics=model)
        return UrdfRobot.from_model(model, name=self.name, source=self.source, description=self.description)

    # ------------------------------------------------------------------ outputs
    @cached_property
    def _urdf_text(self) -> str:
        from .meshes import urdf_with_absolute_meshes

        return urdf_with_absolute_meshes(self.urdf_path)

    def urdf(self) -> str:
        """The URDF text PyBullet loads: the file with every mesh path made absolute."""
        return self._urdf_text

    def urdf_hash(self) -> str:
        return hashlib.sha256(self.urdf().encode()).hexdigest()

    def to_toml(self) -> str:
        """The robot TOML that ``load_robot`` reads back to an equal robot (the URDF by its
        absolute path)."""
        m = self.kinematics
        out = [f"name = {toml_str(self.name)}"]
        if self.description:
            out.append(f"description = {toml_str(self.description)}")
        out += [f"urdf = {toml_str(str(self.urdf_path))}", f"base = {toml_str(m.base)}", f"tip = {toml_str(m.tip)}",
                f"home = {toml_list(self.home)}", "", f"[limits]  # per joint, base to tip ({', '.join(self.units)})",
                f"velocity = {toml_list(self.velocity)}"]
        if self.tracking is not None:
            out.append(f"tracking = {toml_list(self.tracking)}")
        out += ["", "[mapping]  # q_model = scale * q_real + offset", f"scale = {toml_list(self.mapping_scale)}",
                f"offset = {toml_list(self.mapping_offset)}"]
        return "\n".join(out) + "\n"

    def __repr__(self) -> str:
        return f"UrdfRobot({self.name!r}, nq={self.nq}, joints={list(self.joint_names)}, urdf={str(self.urdf_path)!r})"


#: any armtwin robot: a family parameter set or a URDF robot
Robot = Union["ParameterSet", UrdfRobot]


def family_of(robot: object):
    """The robot's :class:`~armtwin.urdf.families.Family`, or None for a URDF robot."""
    return getattr(robot, "family", None)


def require_family(robot: "Robot", what: str) -> "ParameterSet":
    """``robot`` as a family parameter set, or one ArmtwinError saying that ``what`` needs one."""
    from .params import ParameterSet

    if isinstance(robot, ParameterSet):
        return robot
    raise ArmtwinError(f"{what} needs a robot family's parameter set (its lengths and formulas); {robot.name} is a "
                       f"URDF robot ({getattr(robot, 'source', '?')}); expected a built-in robot or a parameter-set "
                       "TOML")


# ---------------------------------------------------------------------- TOML and overrides
def parse_urdf_robot(data: dict, source: str, base_dir: Path | None = None, *, base: str | None = None,
                     tip: str | None = None) -> UrdfRobot:
    """The URDF robot of a parsed robot TOML (a table with ``urdf = PATH``)."""
    need_keys(data, _TOP_KEYS, {"urdf"}, source)
    rel = Path(read_str(data["urdf"], f"{source}: urdf"))
    path = rel if rel.is_absolute() or base_dir is None else base_dir / rel
    b = base or (read_str(data["base"], f"{source}: base") if "base" in data else None)
    t = tip or (read_str(data["tip"], f"{source}: tip") if "tip" in data else None)
    from .urdf_import import load_urdf

    model = load_urdf(path, base=b, tip=t)
    n = model.nq
    limits = data.get("limits", {})
    need_table(limits, f"{source}: [limits]")
    need_keys(limits, {"velocity", "tracking"}, set(), f"{source}: [limits] of a URDF robot")
    mapping = data.get("mapping", {})
    need_table(mapping, f"{source}: [mapping]")
    need_keys(mapping, {"scale", "offset"}, set(), f"{source}: [mapping]")
    same = base is None and tip is None            # a re-chained robot keeps none of the per-joint values
    vec = lambda table, key, what: read_vec(table[key], n, f"{source}: {what}") if same and key in table else None  # noqa: E731
    return UrdfRobot.from_model(
        model, name=read_str(data["name"], f"{source}: name") if "name" in data else None, source=source,
        velocity=vec(limits, "velocity", "limits.velocity"), tracking=vec(limits, "tracking", "limits.tracking"),
        mapping_scale=vec(mapping, "scale", "mapping.scale"), mapping_offset=vec(mapping, "offset", "mapping.offset"),
        home=vec(data, "home", "home"), description=read_text(data.get("description", ""), f"{source}: description"))


def load_urdf_robot_toml(text: str, source: str, base_dir: Path | None = None, **chain) -> UrdfRobot:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ArmtwinError(f"{source}: not valid TOML ({exc})") from None
    return parse_urdf_robot(data, source, base_dir, **chain)


def apply_urdf_overrides(robot: UrdfRobot, items: Iterable[tuple[str, object]]) -> UrdfRobot:
    """``--set`` for a URDF robot: ``limits.velocity``, ``limits.tracking``, ``mapping.scale``,
    ``mapping.offset``, ``home`` (comma-separated per joint) and ``name``."""
    from .params import _parse_value

    n = robot.nq
    changes: dict[str, object] = {}
    fields = {"limits.velocity": "velocity", "limits.tracking": "tracking", "mapping.scale": "mapping_scale",
              "mapping.offset": "mapping_offset", "home": "home"}
    for key, value in items:
        if key in fields:
            val = _parse_value(value, key)
            changes[fields[key]] = read_vec(val if isinstance(val, list) else [val], n, f"--set {key}")
        elif key == "name":
            changes["name"] = str(value)
        else:
            raise ArmtwinError(f"--set {key}: unknown parameter for a URDF robot; expected one of "
                               f"{', '.join([*fields, 'name'])} (the URDF itself holds the geometry)")
    new = replace(robot, **changes)
    new.validate(where="after --set")
    return new
