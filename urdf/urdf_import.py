"""A :class:`~armtwin.urdf.model.RobotModel` from any URDF file (parsed with yourdfpy).

yourdfpy reads the document; everything it lets through is checked here or in
:mod:`armtwin.urdf.chain_select` (unique names, joints naming existing links, one root, finite
numbers, limits with lower < upper, non-negative masses, meshes that exist): every problem is
one ArmtwinError naming the file and the element. yourdfpy's own log lines are silenced (a
missing mesh is an error here, not a warning).
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from armtwin.errors import ArmtwinError

from .meshes import resolve_mesh
from .model import Geometry, Joint, Link, RobotModel
from .transforms import rpy_from_matrix

__all__ = ["MAX_URDF_BYTES", "MAX_URDF_NAME_CHARS", "load_urdf"]

#: a URDF larger than this is refused (meshes live in their own files)
MAX_URDF_BYTES = 20_000_000
#: robot, link and joint names longer than this are refused (PyBullet copies names into fixed buffers)
MAX_URDF_NAME_CHARS = 200


@contextlib.contextmanager
def _quiet(name: str) -> Iterator[None]:
    logger = logging.getLogger(name)
    level, propagate = logger.level, logger.propagate
    logger.setLevel(logging.CRITICAL + 1)
    logger.propagate = False
    try:
        yield
    finally:
        logger.setLevel(level)
        logger.propagate = propagate


def _parse(path: Path) -> Any:
    import yourdfpy

    if not path.is_file():
        raise ArmtwinError(f"{path}: no such URDF file; expected a path to a .urdf file")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise ArmtwinError(f"{path}: the URDF is {size} bytes; expected at most {MAX_URDF_BYTES}")
    data = path.read_bytes()
    if b"<!ENTITY" in data:
        raise ArmtwinError(f"{path}: the URDF declares XML entities (<!ENTITY>); expected a plain URDF document "
                           f"(expand xacro and entities first)")
    try:
        with _quiet("yourdfpy"):
            return yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=False, load_meshes=False,
                                      load_collision_meshes=False).robot
    except Exception as exc:  # yourdfpy and lxml raise many kinds
        raise ArmtwinError(f"{path}: cannot parse the URDF ({type(exc).__name__}: {exc}); expected a valid URDF "
                           f"document") from None


def _xyz_rpy(origin: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    T = np.eye(4) if origin is None else np.asarray(origin, dtype=float)
    x, y, z = (float(v) for v in T[:3, 3])
    if not np.all(np.isfinite(T)):
        return (x, y, z), (math.nan, math.nan, math.nan)
    return (x, y, z), rpy_from_matrix(T[:3, :3])


def _geometry(elem: Any, what: str, urdf_path: Path) -> Geometry:
    geo = elem.geometry
    xyz, rpy = _xyz_rpy(elem.origin)
    if geo is None:
        raise ArmtwinError(f"{urdf_path}: {what} has no <geometry>; expected a box, cylinder, sphere or mesh")
    if geo.box is not None:
        size = np.asarray(geo.box.size, dtype=float).ravel()
        return Geometry("box", tuple(float(v) for v in size), xyz, rpy)
    if geo.cylinder is not None:
        return Geometry("cylinder", (float(geo.cylinder.radius), float(geo.cylinder.length)), xyz, rpy)
    if geo.sphere is not None:
        return Geometry("sphere", (float(geo.sphere.radius),), xyz, rpy)
    if geo.mesh is not None:
        name = geo.mesh.filename
        if not isinstance(name, str) or not name:
            raise ArmtwinError(f"{urdf_path}: {what} is a mesh without a filename; expected <mesh filename=...>")
        scale = geo.mesh.scale
        sc = np.ones(3) if scale is None else np.broadcast_to(np.asarray(scale, dtype=float).ravel(), (3,))
        a, b, c = (float(v) for v in sc)
        return Geometry("mesh", (), xyz, rpy, filename=name, mesh=resolve_mesh(name, urdf_path, f"{urdf_path}: {what}"),
                        scale=(a, b, c))
    raise ArmtwinError(f"{urdf_path}: {what} has an empty <geometry>; expected a box, cylinder, sphere or mesh")


def _link(lk: Any, urdf_path: Path) -> Link:
    name = lk.name
    if not isinstance(name, str) or not name:
        raise ArmtwinError(f"{urdf_path}: a link has no name; expected <link name=...>")
    inertial = lk.inertial
    if inertial is not None:
        mass = math.nan if inertial.mass is None else float(inertial.mass)
        inertia = np.zeros(3) if inertial.inertia is None else np.asarray(inertial.inertia, dtype=float)
        if not (math.isfinite(mass) and mass >= 0 and np.all(np.isfinite(inertia))):
            raise ArmtwinError(f"{urdf_path}: link {name!r} inertial must have a finite mass >= 0 kg and a finite "
                               f"inertia; got mass={inertial.mass}")
    cols = tuple(_geometry(c, f"link {name!r} collision {i + 1}", urdf_path) for i, c in enumerate(lk.collisions))
    vis = tuple(_geometry(v, f"link {name!r} visual {i + 1}", urdf_path) for i, v in enumerate(lk.visuals))
    return Link(name, cols, vis)


def _num(value: Any, default: float) -> float:
    return default if value is None else float(value)


def _joint(j: Any) -> Joint:
    origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, dtype=float).ravel()
    norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
    if math.isfinite(norm) and norm > 1e-12:
        axis = axis / norm
    lim = j.limit
    movable_limits = j.type in ("revolute", "prismatic")
    lower = _num(getattr(lim, "lower", None), math.nan if movable_limits else -math.inf)
    upper = _num(getattr(lim, "upper", None), math.nan if movable_limits else math.inf)
    if j.type == "continuous":
        lower, upper = -math.inf, math.inf
    return Joint(name=j.name, type=str(j.type), parent=j.parent, child=j.child, origin=origin, axis=axis,
                 lower=lower, upper=upper, velocity=_num(getattr(lim, "velocity", None), math.inf),
                 effort=_num(getattr(lim, "effort", None), math.inf),
                 mimic=None if j.mimic is None else str(j.mimic.joint))


def load_urdf(path: str | Path, *, base: str | None = None, tip: str | None = None) -> RobotModel:
    """The model of the URDF at ``path`` with the chain ``base`` -> ``tip`` (defaults: the root
    link, and the only leaf reached through movable joints)."""
    path = Path(path)
    robot = _parse(path)
    name = robot.name if isinstance(robot.name, str) and robot.name else path.stem
    for kind, items in (("link", robot.links), ("joint", robot.joints)):
        for item in items:
            if isinstance(item.name, str) and len(item.name) > MAX_URDF_NAME_CHARS:
                raise ArmtwinError(f"{path}: a {kind} name is {len(item.name)} characters long; expected at most "
                                   f"{MAX_URDF_NAME_CHARS}")
    if len(name) > MAX_URDF_NAME_CHARS:
        raise ArmtwinError(f"{path}: the robot name is {len(name)} characters long; expected at most "
                           f"{MAX_URDF_NAME_CHARS}")
    links = [_link(lk, path) for lk in robot.links]
    joints = [_joint(j) for j in robot.joints]
    return RobotModel(name, links, joints, base=base, tip=tip, source=path.resolve())
