"""Mesh files of a URDF: found, read (STL, OBJ, DAE through trimesh, scale honoured) and made
loadable from anywhere.

Paths resolve the ROS way, relative to the URDF file:

- ``package://NAME/rest``: searching upward from the URDF's folder, the first folder that is
  called ``NAME`` or holds a folder ``NAME`` gives ``NAME/rest``; then every folder of
  ``ROS_PACKAGE_PATH`` holding ``NAME``; then ``rest`` next to the URDF;
- ``file:///abs/path``, an absolute path, or a path relative to the URDF's folder.

A mesh that is not found, or not STL/OBJ/DAE, is one ArmtwinError naming the link and where it
was looked for. :func:`urdf_with_absolute_meshes` gives the URDF's text with every mesh filename
replaced by its resolved absolute path and nothing else changed, so a simulator can load the text
from a temporary file (PyBullet has no load-from-string; ``Twin`` writes the text to a temporary
file, where relative and ``package://`` paths no longer resolve).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import unquote

import numpy as np

from armtwin.errors import ArmtwinError

from .xml_spans import attr_value_text, splice, start_tags

if TYPE_CHECKING:
    import trimesh

    from .model import Geometry

__all__ = ["MESH_FORMATS", "load_mesh", "resolve_mesh", "urdf_with_absolute_meshes"]

#: mesh file formats armtwin reads (trimesh) and PyBullet loads
MESH_FORMATS = (".stl", ".obj", ".dae")


def resolve_mesh(filename: str, urdf_path: str | Path, what: str = "mesh") -> Path:
    """The absolute path of the mesh ``filename`` of the URDF at ``urdf_path`` (module docstring);
    ``what`` names the element in the error (``link 'link1' collision 1``)."""
    folder = Path(urdf_path).resolve().parent
    tried: str
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://"):].partition("/")
        if not pkg or not rest:
            raise ArmtwinError(f"{what}: mesh {filename!r} is not package://NAME/PATH")
        candidates: list[Path] = []
        for d in (folder, *folder.parents):
            if d.name == pkg:
                candidates.append(d / rest)
            candidates.append(d / pkg / rest)
        for entry in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
            if entry:
                candidates += [Path(entry) / pkg / rest, Path(entry) / rest] if Path(entry).name == pkg \
                    else [Path(entry) / pkg / rest]
        candidates.append(folder / rest)
        found = next((c for c in candidates if c.is_file()), None)
        tried = f"looked for a folder {pkg!r} above {folder} (and in ROS_PACKAGE_PATH) and for {rest!r} next to the URDF"
    else:
        if filename.startswith("file://"):
            raw = unquote(filename[len("file://"):])
        elif "://" in filename:
            raise ArmtwinError(f"{what}: mesh {filename!r} has an unsupported URI scheme; expected package://, "
                               f"file:// or a path")
        else:
            raw = filename
        path = Path(raw) if os.path.isabs(raw) else folder / raw
        found = path if path.is_file() else None
        tried = f"looked for {path}"
    if found is None:
        raise ArmtwinError(f"{what}: mesh {filename!r} not found; {tried}")
    if found.suffix.lower() not in MESH_FORMATS:
        raise ArmtwinError(f"{what}: mesh {filename!r} is a {found.suffix or 'suffix-less'} file; expected one of "
                           f"{', '.join(f[1:].upper() for f in MESH_FORMATS)}")
    return found.resolve()


def load_mesh(geometry: "Geometry") -> "trimesh.Trimesh":
    """The triangle mesh of a mesh element, in its own frame with the URDF's ``scale`` applied
    (not yet its ``origin``: ``mesh.apply_transform(geometry.origin)`` puts it in the link's frame)."""
    import trimesh

    if geometry.kind != "mesh" or geometry.mesh is None:
        raise ArmtwinError(f"expected a mesh element; got a {geometry.kind}")
    path = geometry.mesh
    try:
        loaded = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh and its format readers raise many kinds
        raise ArmtwinError(f"cannot read the mesh {path} ({type(exc).__name__}: {exc}); expected an STL, OBJ or "
                           f"DAE file") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ArmtwinError(f"the mesh {path} holds no triangles; expected a triangle mesh")
    vertices = np.asarray(loaded.vertices, dtype=float)
    if not np.all(np.isfinite(vertices)):
        raise ArmtwinError(f"the mesh {path} has non-finite vertices")
    mesh = trimesh.Trimesh(vertices=vertices * np.asarray(geometry.scale, dtype=float),
                           faces=np.asarray(loaded.faces), process=False)
    if np.prod(np.sign(geometry.scale)) < 0:       # a mirroring scale turns the faces inside out
        mesh.invert()
    return mesh


def urdf_with_absolute_meshes(urdf_path: str | Path) -> str:
    """The text of the URDF at ``urdf_path`` with every ``<mesh filename>`` of its links replaced by
    the resolved absolute path (ArmtwinError for a mesh that is not found); every other byte kept."""
    path = Path(urdf_path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ArmtwinError(f"{path}: cannot read the URDF ({exc})") from None
    edits = []
    counts: dict[tuple[str, str], int] = {}
    for tag in start_tags(text):
        if len(tag.path) < 3 or tag.path[:2] != ("robot", "link") or tag.path[2] not in ("collision", "visual"):
            continue
        link = tag.parents[1]
        key = (link.attrs["name"].value if "name" in link.attrs else "?", tag.path[2])
        if len(tag.path) == 3:
            counts[key] = counts.get(key, 0) + 1
        if tag.path[3:] != ("geometry", "mesh") or "filename" not in tag.attrs:
            continue
        element = tag.path[2]
        attr = tag.attrs["filename"]
        resolved = resolve_mesh(attr.value, path, f"{path}: link {key[0]!r} {element} {counts.get(key, 1)}")
        edits.append((attr.start, attr.end, attr_value_text(str(resolved), attr.quote)))
    return splice(text, edits)
