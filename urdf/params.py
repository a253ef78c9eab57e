"""Parameter sets: a robot family plus its lengths, joint limits, collision geometry and mapping.

A parameter set is a TOML file (see ``urdf/robots/*.toml``)::

    name = "hebi-rrr"
    family = "rrr"
    description = "..."

    [lengths]            # metres
    l1 = 0.086
    ...
    [limits]             # per joint, base to tip: rad (revolute) or m (prismatic)
    lower = [...]
    upper = [...]
    velocity = [...]     # rad/s or m/s
    effort = [...]       # N m or N
    tracking = [...]     # optional: largest |measured - commanded| per joint (rad or m)
    [geometry]           # collision shapes, metres (see GEOMETRY_KEYS)
    ...
    [mapping]            # optional: q_model = scale * q_real + offset
    scale = [1, -1, -1]
    offset = [0, 0, 0.5]
    [uncertainty]        # optional: how well the lengths are known (see LengthUncertainty)
    std = {l2 = 0.0003}  # standard errors (m); lengths left out are known exactly
    covariance = [[...], ...]   # or the full covariance (m^2), rows and columns in [lengths] order

Anywhere a robot is asked for, a built-in name (``hebi-rrr``) or a path to a TOML file works,
and single values can be overridden with ``NAME=VALUE`` strings (``l3=0.27``,
``limits.upper=2,1.9,2.6``, ``geometry.base_radius=0.06``, ``uncertainty.std.l2=0.002``).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Literal, Mapping, overload

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import parse_toml

from .families import Family, get_family
from .toml_fields import need_keys, need_table, read_float, read_str, read_text, read_vec, toml_list, toml_num, toml_str
from .uncertainty import LengthUncertainty, check_uncertainty, parse_uncertainty

if TYPE_CHECKING:
    from .model import RobotModel
    from .robot import Robot

#: collision geometry keys, their meaning and whether they are per-link lists
GEOMETRY_KEYS: dict[str, str] = {
    "base_radius": "radius of the base cylinder (m)",
    "base_height": "height of the base cylinder (m)",
    "link_radius": "radius of link1, link2, link3 (m, three values)",
    "gripper_size": "gripper box extents x, y, z (m, three values)",
    "density": "material density used for masses and inertias (kg/m^3)",
}
_GEOMETRY_LISTS = {"link_radius": 3, "gripper_size": 3}
_LIMIT_KEYS = ("lower", "upper", "velocity", "effort")
_MAPPING_KEYS = ("scale", "offset")
_TOP_KEYS = {"name", "family", "description", "lengths", "limits", "geometry", "mapping", "uncertainty"}

#: plausible ranges: a value outside is a typo or a unit mix-up (mm for m), refused with its range
MAX_LENGTH_M = 10.0          # lengths in (0, 10] m; a signed length within [-10, 10] m
MAX_TRAVEL_M = 10.0          # a prismatic joint's limits within [-10, 10] m
MAX_VELOCITY = 100.0         # rad/s or m/s
MAX_EFFORT = 10_000.0        # N m or N
MAX_DENSITY = 100_000.0      # kg/m^3 (osmium: 22 590)
MAX_MAPPING_SCALE = 1000.0   # |scale| in [1e-6, 1000]
MIN_MAPPING_SCALE = 1e-6
MAX_MAPPING_OFFSET = 10.0    # rad or m
MAX_NAME_CHARS = 200         # the robot name goes into the URDF (PyBullet crashes past ~1000 bytes)
MAX_DESCRIPTION_CHARS = 10_000


def builtin_robots() -> list[str]:
    """Names of the parameter sets shipped in ``urdf/robots/``."""
    from armtwin.io import builtin_names

    return builtin_names(__package__ or "armtwin.urdf", "robots")


@dataclass(frozen=True, eq=False)
class ParameterSet:
    """One robot: family, lengths, joint limits, collision geometry and real<->model mapping."""

    name: str
    family: Family
    lengths: dict[str, float]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    geometry: dict[str, object]
    mapping_scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    mapping_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: per joint: how far the measured joint may trail its command (rad or m; None: the safety layer's default)
    tracking: np.ndarray | None = None
    #: how well the lengths are known (None: exactly, as far as armtwin is told)
    uncertainty: LengthUncertainty | None = None
    description: str = ""
    source: str = "<memory>"

    #: a family robot (a URDF robot's kind is "urdf", :class:`armtwin.urdf.robot.UrdfRobot`)
    kind = "family"

    # ------------------------------------------------------------------ the model's sizes
    @property
    def nq(self) -> int:
        """The number of joints (the family's)."""
        return self.family.n_joints

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The joints' URDF names, base to tip."""
        return tuple(self.family.joint_names)

    @property
    def joint_types(self) -> tuple[str, ...]:
        return tuple(self.family.joint_types)

    @property
    def units(self) -> tuple[str, ...]:
        """Per joint 'rad' or 'm'."""
        return tuple(self.family.joint_unit(j) for j in range(self.nq))

    def joint_unit(self, j: int) -> str:
        return self.family.joint_unit(j)

    @property
    def default_scene(self) -> str:
        """The built-in scene ``"default"`` means for this robot (the family's)."""
        return self.family.default_scene

    @property
    def task_tolerance(self) -> float:
        return self.family.task_tolerance

    @property
    def task_held_radius(self) -> float:
        return self.family.task_held_radius

    @property
    def notes(self) -> list[str]:
        """Lines a command prints about the robot (none for a parameter set)."""
        return []

    def camera(self) -> dict | None:
        """The family's three-quarter view framing the arm's reach."""
        return self.family.camera(self.lengths)

    # ------------------------------------------------------------------ views
    @property
    def p(self) -> np.ndarray:
        """The lengths as an array in ``family.param_names`` order."""
        return np.array([self.lengths[k] for k in self.family.param_names], dtype=float)

    @property
    def home(self) -> np.ndarray:
        """The home pose (the family's, all zeros unless it says otherwise) clipped into the joint
        limits: where the arm starts and rests."""
        return np.clip(self.family.home_pose(), self.lower, self.upper)

    def with_lengths(self, lengths: Mapping[str, float], name: str | None = None) -> "ParameterSet":
        """A copy with some lengths replaced; everything else kept."""
        new = dict(self.lengths)
        for k, v in lengths.items():
            if k not in new:
                raise ArmtwinError(
                    f"{self.name}: unknown length {k!r}; expected one of {', '.join(self.family.param_names)}"
                )
            new[k] = float(v)
        ps = replace(self, lengths=new, name=name or self.name)
        _validate(ps)
        return ps

    def with_mapping(self, *, offset=None, scale=None) -> "ParameterSet":
        """A copy with the real->model joint mapping replaced (``q_model = scale * q_real + offset``)."""
        n = self.family.n_joints
        new = replace(
            self,
            mapping_offset=self.mapping_offset if offset is None else read_vec(list(offset), n, "mapping.offset"),
            mapping_scale=self.mapping_scale if scale is None else read_vec(list(scale), n, "mapping.scale"),
        )
        _validate(new)
        return new

    def with_uncertainty(self, uncertainty: "LengthUncertainty | None") -> "ParameterSet":
        """A copy with the lengths' uncertainty replaced (None: the lengths count as exact)."""
        new = replace(self, uncertainty=uncertainty)
        _validate(new)
        return new

    def check_q(self, q, what: str = "joint state") -> np.ndarray:
        """Return ``q`` as a float array, or raise ArmtwinError when it is malformed or out of limits."""
        arr = np.asarray(q, dtype=float) if _is_numeric(q) else None
        n = self.family.n_joints
        if arr is None or arr.shape != (n,):
            raise ArmtwinError(f"{what} must be {n} numbers ({', '.join(self.joint_names)}, base to tip); got {q!r}")
        if not np.all(np.isfinite(arr)):
            raise ArmtwinError(f"{what} must be finite; got {arr.tolist()}")
        tol = 1e-9
        for j in range(n):
            if not (self.lower[j] - tol <= arr[j] <= self.upper[j] + tol):
                unit = self.family.joint_unit(j)
                raise ArmtwinError(
                    f"{what}: joint {j + 1} = {arr[j]:.6g} {unit} is outside {self.name}'s limits "
                    f"[{self.lower[j]:.6g}, {self.upper[j]:.6g}] {unit}"
                )
        return arr

    def within_limits(self, q, tol: float = 1e-9) -> np.ndarray:
        """Boolean mask over the leading axes of ``q`` (..., 3): inside the joint limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)

    def tcp(self, q) -> np.ndarray:
        """Symbolic-model base2tcp position for ``q`` (..., 3)."""
        return self.family.fk(q, self.p)

    def model(self) -> "RobotModel":
        """The numeric kinematic model of this set (:meth:`RobotModel.from_params`): FK, Jacobian,
        frames and named quantities for any number of joints (built once per set)."""
        cached = self.__dict__.get("_model")
        if cached is None:
            from .model import RobotModel

            cached = RobotModel.from_params(self)
            object.__setattr__(self, "_model", cached)
        return cached

    # ------------------------------------------------------------------ outputs
    def urdf(self) -> str:
        from .writer import urdf_text

        return urdf_text(self)

    def urdf_hash(self) -> str:
        return hashlib.sha256(self.urdf().encode()).hexdigest()

    def to_toml(self) -> str:
        """TOML text that ``load_robot`` reads back to an equal parameter set."""
        fam = self.family
        out = [f"name = {toml_str(self.name)}", f"family = {toml_str(fam.name)}"]
        if self.description:
            out.append(f"description = {toml_str(self.description)}")
        out += ["", "[lengths]  # metres"]
        out += [f"{k} = {toml_num(self.lengths[k])}" for k in fam.param_names]
        units = ", ".join(fam.joint_unit(j) for j in range(fam.n_joints))
        out += ["", f"[limits]  # per joint, base to tip ({units})"]
        for key in _LIMIT_KEYS:
            out.append(f"{key} = {toml_list(getattr(self, key))}")
        if self.tracking is not None:
            out.append(f"tracking = {toml_list(self.tracking)}")
        out += ["", "[geometry]  # collision shapes, metres"]
        for key in GEOMETRY_KEYS:
            val = self.geometry[key]
            out.append(f"{key} = {toml_list(val) if isinstance(val, (list, tuple, np.ndarray)) else toml_num(val)}")
        out += ["", "[mapping]  # q_model = scale * q_real + offset"]
        out.append(f"scale = {toml_list(self.mapping_scale)}")
        out.append(f"offset = {toml_list(self.mapping_offset)}")
        if self.uncertainty is not None:
            out += ["", *self.uncertainty.toml_lines()]
        return "\n".join(out) + "\n"


# ---------------------------------------------------------------------- loading
@overload
def load_robot(robot: "ParameterSet | Literal['hebi-rrr', 'makeblock-rrp']",
               overrides: Iterable[str] | Mapping | None = None, *, base: None = None,
               tip: None = None) -> ParameterSet: ...
@overload
def load_robot(robot: "str | Path | Robot", overrides: Iterable[str] | Mapping | None = None, *,
               base: str | None = None, tip: str | None = None) -> "Robot": ...
def load_robot(robot, overrides=None, *, base=None, tip=None):
    """A robot from a built-in name, a parameter-set TOML, a URDF path (``*.urdf``: its chain
    ``base`` -> ``tip``, defaults as in :func:`armtwin.urdf.load_urdf`) or a robot TOML naming a
    URDF, with ``overrides`` (``--set NAME=VALUE`` strings or a mapping) applied."""
    from .robot import UrdfRobot, is_urdf_path, parse_urdf_robot

    if isinstance(robot, (ParameterSet, UrdfRobot)):
        out = robot
    elif is_urdf_path(robot):
        out = UrdfRobot.from_urdf(robot, base=base, tip=tip)
    else:
        from armtwin.io import read_builtin_or_file

        text, source, base_dir = read_builtin_or_file(str(robot), package=__package__ or "armtwin.urdf",
                                                      folder="robots", kind="robot")
        data = _toml(text, source)
        if "urdf" in data:
            out = parse_urdf_robot(data, source, base_dir, base=base, tip=tip)
        else:
            out = _parse_params(data, source)
    if isinstance(out, ParameterSet) and (base or tip):
        raise ArmtwinError(f"--base/--tip choose the chain of a URDF; {out.name} is a {out.family.name} parameter set "
                           "with one chain; expected a URDF path with them")
    if isinstance(out, UrdfRobot) and (base or tip) and isinstance(robot, UrdfRobot):
        out = out.with_chain(base=base, tip=tip)
    if overrides:
        out = apply_overrides(out, overrides)
    return out


def load_params(robot: "str | Path | ParameterSet", overrides: Iterable[str] | Mapping | None = None) -> ParameterSet:
    """:func:`load_robot` for what needs a family parameter set (ArmtwinError for a URDF robot)."""
    from .robot import require_family

    return require_family(load_robot(robot, overrides), "this")


def _toml(text: str, source: str) -> dict:
    return parse_toml(text, source)


def parse_robot_toml(text: str, source: str = "<string>", base_dir: Path | None = None) -> "Robot":
    """Parse and validate robot TOML text: a parameter set, or a URDF robot (``urdf = PATH``,
    relative to ``base_dir``)."""
    data = _toml(text, source)
    if "urdf" in data:
        from .robot import parse_urdf_robot

        return parse_urdf_robot(data, source, base_dir)
    return _parse_params(data, source)


def _parse_params(data: dict, source: str) -> ParameterSet:
    where = source
    need_keys(data, _TOP_KEYS, {"name", "family", "lengths", "limits", "geometry"}, where)
    try:
        family = get_family(read_str(data["family"], f"{where}: family"))
    except ArmtwinError as exc:
        raise ArmtwinError(f"{where}: {exc}") from None
    lengths_t = data["lengths"]
    need_table(lengths_t, f"{where}: [lengths]")
    need_keys(lengths_t, set(family.param_names), set(family.param_names), f"{where}: [lengths] of a {family.name} robot")
    lengths = {k: read_float(lengths_t[k], f"{where}: lengths.{k}") for k in family.param_names}
    limits_t = data["limits"]
    need_table(limits_t, f"{where}: [limits]")
    need_keys(limits_t, set(_LIMIT_KEYS) | {"tracking"}, {"lower", "upper"}, f"{where}: [limits]")
    n = family.n_joints
    lim = {
        k: read_vec(limits_t[k], n, f"{where}: limits.{k}") for k in _LIMIT_KEYS if k in limits_t
    }
    lim.setdefault("velocity", np.full(n, 1.0))
    lim.setdefault("effort", np.full(n, 10.0))
    geo_t = data["geometry"]
    need_table(geo_t, f"{where}: [geometry]")
    need_keys(geo_t, set(GEOMETRY_KEYS), set(GEOMETRY_KEYS) - {"density"}, f"{where}: [geometry]")
    geometry: dict[str, object] = {"density": 1000.0}
    for key in GEOMETRY_KEYS:
        if key not in geo_t:
            continue
        if key in _GEOMETRY_LISTS:
            geometry[key] = read_vec(geo_t[key], _GEOMETRY_LISTS[key], f"{where}: geometry.{key}").tolist()
        else:
            geometry[key] = read_float(geo_t[key], f"{where}: geometry.{key}")
    map_t = data.get("mapping", {})
    need_table(map_t, f"{where}: [mapping]")
    need_keys(map_t, set(_MAPPING_KEYS), set(), f"{where}: [mapping]")
    scale = read_vec(map_t.get("scale", [1.0] * n), n, f"{where}: mapping.scale")
    offset = read_vec(map_t.get("offset", [0.0] * n), n, f"{where}: mapping.offset")
    ps = ParameterSet(
        name=read_str(data["name"], f"{where}: name"),
        family=family,
        lengths=lengths,
        lower=lim["lower"],
        upper=lim["upper"],
        velocity=lim["velocity"],
        effort=lim["effort"],
        geometry=geometry,
        mapping_scale=scale,
        mapping_offset=offset,
        tracking=read_vec(limits_t["tracking"], n, f"{where}: limits.tracking") if "tracking" in limits_t else None,
        uncertainty=parse_uncertainty(data["uncertainty"], family, where) if "uncertainty" in data else None,
        description=read_text(data.get("description", ""), f"{where}: description"),
        source=source,
    )
    _validate(ps)
    return ps


@overload
def apply_overrides(ps: ParameterSet, overrides: Iterable[str] | Mapping) -> ParameterSet: ...
@overload
def apply_overrides(ps: "Robot", overrides: Iterable[str] | Mapping) -> "Robot": ...
def apply_overrides(ps, overrides):
    """Apply ``NAME=VALUE`` overrides (strings) or a ``{name: value}`` mapping."""
    items = list(overrides.items()) if isinstance(overrides, Mapping) else [_split(s) for s in overrides]
    if not isinstance(ps, ParameterSet):
        from .robot import apply_urdf_overrides

        return apply_urdf_overrides(ps, items)
    lengths = dict(ps.lengths)
    changes: dict[str, object] = {}
    geometry = dict(ps.geometry)
    n = ps.family.n_joints
    unc = ps.uncertainty
    for key, value in items:
        if key in lengths:
            lengths[key] = read_float(_parse_value(value, key), f"--set {key}")
        elif key.startswith("limits.") and key[7:] in _LIMIT_KEYS + ("tracking",):
            changes[key[7:]] = read_vec(_parse_value(value, key), n, f"--set {key}")
        elif key.startswith("mapping.") and key[8:] in _MAPPING_KEYS:
            changes["mapping_" + key[8:]] = read_vec(_parse_value(value, key), n, f"--set {key}")
        elif key.startswith("geometry.") and key[9:] in GEOMETRY_KEYS:
            g = key[9:]
            val = _parse_value(value, key)
            if g in _GEOMETRY_LISTS:
                geometry[g] = read_vec(val, _GEOMETRY_LISTS[g], f"--set {key}").tolist()
            else:
                geometry[g] = read_float(val, f"--set {key}")
        elif key.startswith("uncertainty.std.") and key[16:] in lengths:
            base = unc or LengthUncertainty.exact(ps.family.param_names)
            unc = base.with_std(key[16:], read_float(_parse_value(value, key), f"--set {key}"))
        elif key == "name":
            changes["name"] = str(value)
        else:
            allowed = list(ps.family.param_names) + [f"limits.{k}" for k in _LIMIT_KEYS]
            allowed += [f"geometry.{k}" for k in GEOMETRY_KEYS] + [f"mapping.{k}" for k in _MAPPING_KEYS]
            allowed += [f"uncertainty.std.{k}" for k in ps.family.param_names]
            raise ArmtwinError(
                f"--set {key}: unknown parameter for a {ps.family.name} robot; expected one of {', '.join(allowed)}"
            )
    new = replace(ps, lengths=lengths, geometry=geometry, uncertainty=unc, **changes)
    _validate(new, where="after --set")
    return new


# ---------------------------------------------------------------------- validation
def _validate(ps: ParameterSet, where: str | None = None) -> None:
    """Every number finite and within its plausible range (the constants above), names strings."""
    src = f"{ps.source} ({where})" if where else ps.source
    fam = ps.family
    if not isinstance(ps.name, str) or not ps.name:
        raise ArmtwinError(f"{src}: name must be a non-empty string; got {ps.name!r}")
    if len(ps.name) > MAX_NAME_CHARS:
        raise ArmtwinError(f"{src}: name is {len(ps.name)} characters long; expected at most {MAX_NAME_CHARS}")
    if not isinstance(ps.description, str) or len(ps.description) > MAX_DESCRIPTION_CHARS:
        raise ArmtwinError(f"{src}: description must be a string of at most {MAX_DESCRIPTION_CHARS} characters; "
                           f"got {type(ps.description).__name__} of length {len(str(ps.description))}")
    for k, v in ps.lengths.items():
        if not math.isfinite(v):
            raise ArmtwinError(f"{src}: length {k} must be finite; got {v}")
        if k in fam.signed_params:
            if not abs(v) <= MAX_LENGTH_M:
                raise ArmtwinError(f"{src}: length {k} = {v:g} m is implausible; expected a value within "
                                   f"[-{MAX_LENGTH_M:g}, {MAX_LENGTH_M:g}] m")
        elif not 0 < v <= MAX_LENGTH_M:
            raise ArmtwinError(f"{src}: length {k} must be > 0 and <= {MAX_LENGTH_M:g} m; got {v:g}")
    arrays = {"limits.lower": ps.lower, "limits.upper": ps.upper, "limits.velocity": ps.velocity,
              "limits.effort": ps.effort, "mapping.scale": ps.mapping_scale, "mapping.offset": ps.mapping_offset}
    for key, arr in arrays.items():
        arr = np.asarray(arr, dtype=float)
        if arr.shape != (fam.n_joints,) or not np.all(np.isfinite(arr)):
            raise ArmtwinError(f"{src}: {key} must be {fam.n_joints} finite numbers; got {arr.tolist()}")
    for j in range(fam.n_joints):
        lo, hi = ps.lower[j], ps.upper[j]
        unit = fam.joint_unit(j)
        if not lo < hi:
            raise ArmtwinError(
                f"{src}: joint {j + 1} limits must have lower < upper; got lower={lo:g}, upper={hi:g}"
            )
        if fam.joint_types[j] == "revolute" and (lo < -2 * math.pi - 1e-12 or hi > 2 * math.pi + 1e-12):
            raise ArmtwinError(f"{src}: joint {j + 1} limits must lie within [-2pi, 2pi] rad; got [{lo:g}, {hi:g}]")
        if fam.joint_types[j] != "revolute" and (lo < -MAX_TRAVEL_M or hi > MAX_TRAVEL_M):
            raise ArmtwinError(f"{src}: joint {j + 1} limits must lie within [-{MAX_TRAVEL_M:g}, {MAX_TRAVEL_M:g}] m; "
                               f"got [{lo:g}, {hi:g}]")
        if not 0 < ps.velocity[j] <= MAX_VELOCITY:
            raise ArmtwinError(f"{src}: joint {j + 1} velocity limit must be > 0 and <= {MAX_VELOCITY:g} "
                               f"{unit}/s; got {ps.velocity[j]:g}")
        if not 0 < ps.effort[j] <= MAX_EFFORT:
            raise ArmtwinError(f"{src}: joint {j + 1} effort limit must be > 0 and <= {MAX_EFFORT:g} "
                               f"{'N m' if unit == 'rad' else 'N'}; got {ps.effort[j]:g}")
        if ps.tracking is not None and not 0 < ps.tracking[j] <= (MAX_TRAVEL_M if unit == "m" else 2 * math.pi):
            raise ArmtwinError(f"{src}: joint {j + 1} tracking tolerance must be > 0 and within the joint's scale; "
                               f"got {ps.tracking[j]:g}")
    for key in GEOMETRY_KEYS:
        val = np.atleast_1d(np.asarray(ps.geometry[key], dtype=float))
        top = MAX_DENSITY if key == "density" else MAX_LENGTH_M
        unit = "kg/m^3" if key == "density" else "m"
        if not (np.all(np.isfinite(val)) and np.all(val > 0) and np.all(val <= top)):
            raise ArmtwinError(f"{src}: geometry.{key} must be > 0 and <= {top:g} {unit}; got {ps.geometry[key]}")
    scale = np.abs(ps.mapping_scale)
    if np.any(scale == 0):
        raise ArmtwinError(f"{src}: mapping.scale must be non-zero per joint; got {ps.mapping_scale.tolist()}")
    if np.any(scale < MIN_MAPPING_SCALE) or np.any(scale > MAX_MAPPING_SCALE):
        raise ArmtwinError(f"{src}: mapping.scale must have |scale| within [{MIN_MAPPING_SCALE:g}, "
                           f"{MAX_MAPPING_SCALE:g}] per joint; got {ps.mapping_scale.tolist()}")
    if np.any(np.abs(ps.mapping_offset) > MAX_MAPPING_OFFSET):
        raise ArmtwinError(f"{src}: mapping.offset must lie within [-{MAX_MAPPING_OFFSET:g}, {MAX_MAPPING_OFFSET:g}] "
                           f"per joint; got {ps.mapping_offset.tolist()}")
    if ps.uncertainty is not None:
        check_uncertainty(ps, src)


def _is_numeric(q) -> bool:
    try:
        np.asarray(q, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


def _split(item: str) -> tuple[str, str]:
    if not isinstance(item, str) or "=" not in item:
        raise ArmtwinError(f"--set expects NAME=VALUE (e.g. l3=0.27); got {item!r}")
    key, value = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ArmtwinError(f"--set expects NAME=VALUE (e.g. l3=0.27); got {item!r}")
    return key, value.strip()


def _parse_value(value, key: str):
    if not isinstance(value, str):
        return value
    try:
        parts = [float(v) for v in value.split(",")] if value else []
    except ValueError:
        raise ArmtwinError(f"--set {key}={value}: expected a number (or comma-separated numbers)") from None
    if not parts:
        raise ArmtwinError(f"--set {key}=: expected a number (or comma-separated numbers)")
    return parts[0] if len(parts) == 1 else parts
