"""Scenes: obstacles around the arm, read from TOML.

A scene file (``twin/scenes/*.toml``)::

    name = "default-rrr"

    [ground]            # optional: a table at height z (m); everything below it is solid
    z = 0.0

    [[obstacle]]
    name = "post"
    shape = "box"       # box | sphere | cylinder | mesh
    size = [0.04, 0.04, 0.30]           # box: full extents (m)
    position = [0.22, 0.20, 0.15]       # centre in the base frame (m)
    rpy = [0.0, 0.0, 0.0]               # optional orientation (rad)

    [[obstacle]]
    name = "ball"
    shape = "sphere"
    radius = 0.05
    position = [0.30, -0.15, 0.25]

    # cylinder: radius, length (along its local z); mesh: file (relative to the TOML), scale

Every obstacle is a solid, and so is everything below the ground plane (the twin makes it a box
100 m deep). A mesh is a solid when it is closed (every edge shared by exactly two faces), else a
surface (:mod:`armtwin.twin.solid`); the twin tells which (``Twin.obstacle_kinds``).

The built-in name ``default`` resolves to the robot family's default scene (``default-rrr``,
``default-rrp``; ``family.default_scene``).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError
from armtwin.io import builtin_names, file_sha256, parse_toml, read_builtin_or_file
from armtwin.values import finite

SHAPES = ("box", "sphere", "cylinder", "mesh")
GROUND_NAME = "ground"

#: limits on a mesh obstacle, checked before PyBullet sees it (PyBullet itself takes at most
#: 131072 vertices and 524288 indices, and accepts out-of-range indices without a word)
MAX_MESH_BYTES = 64 << 20
MAX_MESH_VERTICES = 100_000
MAX_MESH_FACES = 100_000
#: every number of a scene lies within this distance of the base (m): larger is a unit mix-up
MAX_SCENE_EXTENT_M = 100.0


@dataclass(frozen=True)
class Obstacle:
    """One static obstacle; sizes in metres, pose in the robot's base frame."""

    name: str
    shape: str
    position: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    size: tuple[float, float, float] | None = None  # box extents
    radius: float | None = None  # sphere, cylinder
    length: float | None = None  # cylinder
    mesh_file: str | None = None  # absolute path
    scale: float = 1.0
    mesh_sha256: str | None = None

    def as_dict(self) -> dict:
        d = {"name": self.name, "shape": self.shape, "position": list(self.position), "rpy": list(self.rpy)}
        for key in ("size", "radius", "length", "scale", "mesh_sha256"):
            val = getattr(self, key)
            if val is not None:
                d[key] = list(val) if isinstance(val, tuple) else val
        return d

    def load_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The mesh as ``(vertices (V, 3), faces (F, 3))``, scaled, via trimesh, checked: at least
        one face, at most ``MAX_MESH_FACES`` faces and ``MAX_MESH_VERTICES`` vertices, every
        vertex finite (a NaN must not make the obstacle vanish), every face index in range."""
        import trimesh

        where = f"obstacle {self.name!r}: mesh {self.mesh_file}"
        try:
            # process=False: trimesh's clean-up would silently drop non-finite vertices and the faces
            # using them; armtwin refuses such a mesh instead
            mesh = trimesh.load(self.mesh_file, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types (IndexError for a face past the vertices)
            raise ArmtwinError(f"{where}: cannot load it ({type(exc).__name__}: {exc}); expected an STL, OBJ "
                               "or PLY triangle mesh") from None
        tri = cast("trimesh.Trimesh", mesh)   # force="mesh": one Trimesh
        return check_mesh(np.asarray(tri.vertices), np.asarray(tri.faces), where, scale=self.scale)


def check_mesh(vertices: ArrayLike, faces: ArrayLike, where: str, *, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices * scale, faces)`` as float (V, 3) and int (F, 3) arrays, or one ArmtwinError
    line saying what is wrong (see :meth:`Obstacle.load_mesh`)."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1:] != (3,) or f.ndim != 2 or f.shape[1:] != (3,) or len(f) == 0:
        raise ArmtwinError(f"{where} has no triangle faces (vertices {v.shape}, faces {f.shape}); expected a "
                           "triangle mesh")
    if len(f) > MAX_MESH_FACES or len(v) > MAX_MESH_VERTICES:
        raise ArmtwinError(f"{where} has {len(f)} faces and {len(v)} vertices; expected at most {MAX_MESH_FACES} "
                           f"faces and {MAX_MESH_VERTICES} vertices (simplify it, e.g. with a decimation filter)")
    if not np.issubdtype(f.dtype, np.integer):
        raise ArmtwinError(f"{where}: face indices must be whole numbers; got {f.dtype}")
    bad = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if bad.size:
        raise ArmtwinError(f"{where}: vertex {int(bad[0]) + 1} is {v[bad[0]].tolist()} ({bad.size} non-finite "
                           "vertices); expected finite coordinates")
    out_of_range = np.flatnonzero(np.any((f < 0) | (f >= len(v)), axis=1))
    if out_of_range.size:
        raise ArmtwinError(f"{where}: face {int(out_of_range[0]) + 1} uses vertex indices {f[out_of_range[0]].tolist()}; "
                           f"expected indices within 0..{len(v) - 1}")
    scaled = v * float(scale)
    extent = float(np.max(np.abs(scaled))) if scaled.size else 0.0
    if not extent <= MAX_SCENE_EXTENT_M:
        raise ArmtwinError(f"{where}: scaled by {scale:g} it reaches {extent:g} m from its origin; expected a "
                           f"mesh within {MAX_SCENE_EXTENT_M:g} m (is the scale or the unit wrong?)")
    return scaled, f.astype(np.int64)


@dataclass(frozen=True)
class Scene:
    """Obstacles and an optional ground plane (``ground_z``) around the arm."""

    name: str = "empty"
    obstacles: tuple[Obstacle, ...] = ()
    ground_z: float | None = None
    source: str = "<memory>"
    toml_text: str = field(default="", repr=False, compare=False)

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "ground_z": self.ground_z,
            "obstacles": [o.as_dict() for o in self.obstacles],
        }

    def hash(self) -> str:
        """sha256 of the resolved scene (mesh files by content), stable across machines."""
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()

    @property
    def names(self) -> tuple[str, ...]:
        base = (GROUND_NAME,) if self.ground_z is not None else ()
        return base + tuple(o.name for o in self.obstacles)


def builtin_scenes() -> list[str]:
    """Names of the scenes shipped in ``twin/scenes/``."""
    return builtin_names(__package__ or "armtwin.twin", "scenes")


def load_scene(spec: "str | Path | Scene | None", family: str | None = None) -> Scene:
    """A scene from a built-in name, a TOML path, a Scene (returned as is), or None (empty).

    ``"default"`` is the family's default scene (``family.default_scene``; ``default-rrr`` when no
    family is given); ``"none"`` is the empty scene.
    """
    if spec is None or isinstance(spec, Scene):
        return spec if spec is not None else Scene()
    spec = str(spec)
    if spec == "none":
        return Scene()
    if spec == "default":
        from armtwin.urdf import get_family

        spec = get_family(family or "rrr").default_scene
        if spec == "none":
            return Scene()
    text, source, base_dir = read_builtin_or_file(spec, package=__package__ or "armtwin.twin", folder="scenes",
                                                  kind="scene")
    return parse_scene(text, source, base_dir=base_dir)


def robot_scene(spec: "str | Path | Scene | None", robot: Any) -> Scene:
    """:func:`load_scene` for ``robot``: ``"default"`` is the robot's default scene
    (``robot.default_scene``: a family's, ``"none"`` for a URDF robot)."""
    if isinstance(spec, str) and spec == "default":
        spec = str(getattr(robot, "default_scene", "default"))
    return load_scene(spec)


def parse_scene(text: str, source: str = "<string>", base_dir: Path | None = None) -> Scene:
    data = parse_toml(text, source)
    unknown = sorted(set(data) - {"name", "ground", "obstacle", "description"})
    if unknown:
        raise ArmtwinError(f"{source}: unknown key {unknown[0]!r}; expected name, description, [ground], [[obstacle]]")
    ground_z = None
    if "ground" in data:
        g = data["ground"]
        if not isinstance(g, dict) or set(g) - {"z"}:
            raise ArmtwinError(f"{source}: [ground] takes one key, z (m)")
        ground_z = _num(g.get("z", 0.0), f"{source}: ground.z")
    raw = data.get("obstacle", [])
    if not isinstance(raw, list):
        raise ArmtwinError(f"{source}: obstacles are [[obstacle]] tables")
    obstacles = []
    seen = {GROUND_NAME}
    for i, o in enumerate(raw, 1):
        ob = _obstacle(o, f"{source}: obstacle {i}", base_dir or Path("."))
        if ob.name in seen:
            raise ArmtwinError(f"{source}: obstacle {i}: name {ob.name!r} is used twice; names must be unique")
        seen.add(ob.name)
        obstacles.append(ob)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ArmtwinError(f"{source}: name must be a non-empty string; got {name!r}")
    if not isinstance(data.get("description", ""), str):
        raise ArmtwinError(f"{source}: description must be a string; got {data['description']!r}")
    return Scene(
        name=name,
        obstacles=tuple(obstacles),
        ground_z=ground_z,
        source=source,
        toml_text=text,
    )


_SHAPE_KEYS = {
    "box": {"size"},
    "sphere": {"radius"},
    "cylinder": {"radius", "length"},
    "mesh": {"file"},
}


def _obstacle(o, where: str, base_dir: Path) -> Obstacle:
    if not isinstance(o, dict):
        raise ArmtwinError(f"{where}: must be a table")
    shape = o.get("shape")
    if shape not in SHAPES:
        raise ArmtwinError(f"{where}: shape must be one of {', '.join(SHAPES)}; got {shape!r}")
    name = o.get("name", f"obstacle{where.rsplit(' ', 1)[-1]}")
    if not isinstance(name, str) or not name:
        raise ArmtwinError(f"{where}: name must be a non-empty string")
    where = f"{where} ({name})"
    allowed = {"name", "shape", "position", "rpy"} | _SHAPE_KEYS[shape] | ({"scale"} if shape == "mesh" else set())
    extra = sorted(set(o) - allowed)
    if extra:
        raise ArmtwinError(f"{where}: unknown key {extra[0]!r} for a {shape}; expected {', '.join(sorted(allowed))}")
    missing = sorted(_SHAPE_KEYS[shape] - set(o))
    if "position" not in o:
        missing.insert(0, "position")
    if missing:
        raise ArmtwinError(f"{where}: missing key {missing[0]!r}")
    pos = _vec3(o["position"], f"{where}: position")
    rpy = _vec3(o.get("rpy", [0.0, 0.0, 0.0]), f"{where}: rpy")
    kw: dict = {}
    if shape == "box":
        kw["size"] = _vec3(o["size"], f"{where}: size", positive=True)
    if shape in ("sphere", "cylinder"):
        kw["radius"] = _num(o["radius"], f"{where}: radius", positive=True)
    if shape == "cylinder":
        kw["length"] = _num(o["length"], f"{where}: length", positive=True)
    if shape == "mesh":
        f = o["file"]
        if not isinstance(f, str):
            raise ArmtwinError(f"{where}: file must be a path string")
        path = (base_dir / f).resolve()
        kw["mesh_file"] = str(path)
        kw["mesh_sha256"] = file_sha256(path, f"{where}: mesh file", limit=MAX_MESH_BYTES)
        kw["scale"] = _num(o.get("scale", 1.0), f"{where}: scale", positive=True, limit=1e6)
    return Obstacle(name=name, shape=shape, position=pos, rpy=rpy, **kw)


def _num(v, where: str, positive: bool = False, limit: float = MAX_SCENE_EXTENT_M) -> float:
    """A finite number (``positive``: > 0) of magnitude at most ``limit`` (m, or rad for angles)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ArmtwinError(f"{where} must be a finite number; got {v!r}")
    x = finite(v, where, positive=positive)
    if abs(x) > limit:
        raise ArmtwinError(f"{where} = {x:g} is implausible; expected a magnitude of at most {limit:g}")
    return x


def _vec3(v, where: str, positive: bool = False, limit: float = MAX_SCENE_EXTENT_M) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise ArmtwinError(f"{where} must be a list of 3 numbers; got {v!r}")
    x, y, z = (_num(c, where, positive, limit) for c in v)
    return x, y, z
