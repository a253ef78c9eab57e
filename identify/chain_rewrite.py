"""A URDF rewritten with identified chain quantities, every other byte as it was.

``JOINT.origin.x|y|z`` values replace the numbers of that joint's ``<origin xyz>`` (only the
changed numbers; the others keep their text). A zero offset ``JOINT.offset`` (true value =
commanded + offset) folds into the joint's origin, which is where a URDF keeps it: a revolute or
continuous joint's ``rpy`` becomes that of ``R_origin @ R(axis, offset)``, a prismatic joint's
``xyz`` moves by ``offset`` along its axis. A joint without ``<origin>`` (or without one of the
attributes) gets it. Comments, element order, formatting, transmissions, Gazebo tags and every
other number stay byte for byte: the text is edited at the attribute spans
(:mod:`armtwin.urdf.xml_spans`), not re-serialised.

The output must load where it is written: a URDF whose mesh paths are relative (or
``package://``) would lose its meshes in another folder, so such a target is refused with a
message (write the copy next to the original).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write, check_output_path
from armtwin.urdf import RobotModel, load_urdf, resolve_mesh
from armtwin.urdf.transforms import axis_rotation, rpy_from_matrix
from armtwin.urdf.xml_spans import StartTag, attr_value_text, splice, start_tags

__all__ = ["OriginChange", "chain_urdf_text", "rewrite_chain_urdf"]

#: (joint, attribute "xyz" or "rpy", old text, new text)
OriginChange = tuple[str, str, str, str]


def _fmt(x: float) -> str:
    return "0" if x == 0.0 else repr(float(x))


def _edit_numbers(raw: str, new: tuple[float, float, float], tol: float) -> str:
    """``raw`` ("a b c") with only the numbers that differ from ``new`` by more than ``tol`` replaced."""
    parts = re.split(r"(\s+)", raw)
    tokens = [i for i, p in enumerate(parts) if p and not p.isspace()]
    try:
        olds = [float(parts[i]) for i in tokens]
    except ValueError:
        olds = []
    if len(olds) != 3:
        return " ".join(_fmt(v) for v in new)
    for i, old, value in zip(tokens, olds, new):
        if abs(old - value) > tol:
            parts[i] = _fmt(value)
    return "".join(parts)


def _targets(model: RobotModel, values: Mapping[str, float]) -> dict[str, dict[str, tuple[float, float, float]]]:
    """joint -> {"xyz": new translation, "rpy": new rotation} for the joints ``values`` touch."""
    per: dict[str, dict[str, object]] = {}
    for name, value in values.items():
        v = float(value)
        if not math.isfinite(v):
            raise ArmtwinError(f"{name} must be finite; got {value!r}")
        joint, comp = model.quantity(name)
        entry = per.setdefault(joint.name, {"xyz": list(joint.xyz), "offset": 0.0})
        if comp is None:
            entry["offset"] = v
        else:
            xyz = entry["xyz"]
            assert isinstance(xyz, list)
            xyz[comp] = v
    out: dict[str, dict[str, tuple[float, float, float]]] = {}
    for jname, entry in per.items():
        joint = model.joint(jname)
        xyz = np.array(entry["xyz"], dtype=float)
        offset = float(entry["offset"])  # type: ignore[arg-type]
        R = joint.origin[:3, :3]
        edits: dict[str, tuple[float, float, float]] = {}
        if offset != 0.0 and joint.type == "prismatic":
            xyz = xyz + R @ joint.axis * offset
        elif offset != 0.0:
            r, p, y = rpy_from_matrix(R @ axis_rotation(joint.axis, offset))
            edits["rpy"] = (r, p, y)
        a, b, c = (float(t) for t in xyz)
        edits["xyz"] = (a, b, c)
        out[jname] = edits
    return out


def chain_urdf_text(urdf_path: str | Path, values: Mapping[str, float], *,
                    model: RobotModel | None = None) -> tuple[str, list[OriginChange]]:
    """The text of the URDF at ``urdf_path`` with the named quantities ``values`` (absolute, as
    :meth:`RobotModel.parameter` reads them) written into the joint origins (module docstring);
    ``model``: the file's model when loaded already (its chain names the joints). Returns the text
    and the changes ``(joint, attribute, old text, new text)``."""
    path = Path(urdf_path)
    model = model if model is not None else load_urdf(path)
    text = path.read_text(encoding="utf-8")
    targets = _targets(model, values)
    joints = {t.attrs["name"].value: t for t in start_tags(text)
              if t.path == ("robot", "joint") and "name" in t.attrs}
    origins: dict[int, StartTag] = {}
    for t in start_tags(text):
        if t.path == ("robot", "joint", "origin") and t.parents[-1].start not in origins:
            origins[t.parents[-1].start] = t
    edits: list[tuple[int, int, str]] = []
    changes: list[OriginChange] = []
    for jname, new in targets.items():
        jtag = joints.get(jname)
        if jtag is None:
            raise ArmtwinError(f"{path}: no <joint name={jname!r}> element to rewrite")
        joint = model.joint(jname)
        old_vals = {"xyz": joint.xyz, "rpy": joint.rpy}
        otag = origins.get(jtag.start)
        if otag is None:
            attrs = " ".join(f'{k}="{" ".join(_fmt(v) for v in new.get(k, old_vals[k]))}"' for k in ("xyz", "rpy"))
            gap = re.match(r"\s*", text[jtag.end:])
            indent = gap.group(0) if gap else ""
            edits.append((jtag.end, jtag.end, f"{indent}<origin {attrs}/>"))
            changes += [(jname, k, "", " ".join(_fmt(v) for v in new[k])) for k in new]
            continue
        for key, value in new.items():
            attr = otag.attrs.get(key)
            if attr is None:
                insert = f' {key}="{" ".join(_fmt(v) for v in value)}"'
                at = otag.start + len("<origin")
                edits.append((at, at, insert))
                changes.append((jname, key, "", insert.strip()))
                continue
            raw = text[attr.start:attr.end]
            tol = 0.0 if key == "xyz" else 1e-15
            new_raw = _edit_numbers(attr.value, value, tol)
            if new_raw != attr.value:
                edits.append((attr.start, attr.end, attr_value_text(new_raw, attr.quote)))
                changes.append((jname, key, raw, new_raw))
    return splice(text, edits), changes


def _check_meshes_resolve(source: Path, out: Path, model: RobotModel) -> None:
    if source.resolve().parent == out.resolve().parent:
        return
    for lk in model.all_links:
        for g in (*lk.collisions, *lk.visuals):
            if g.kind != "mesh" or g.filename is None:
                continue
            try:
                same = resolve_mesh(g.filename, out) == g.mesh
            except ArmtwinError:
                same = False
            if not same:
                raise ArmtwinError(f"{out}: the URDF's mesh {g.filename!r} (link {lk.name!r}) would not resolve from "
                                   f"{out.resolve().parent}; expected the rewritten URDF in the original's folder "
                                   f"{source.resolve().parent}")


def rewrite_chain_urdf(urdf_path: str | Path, values: Mapping[str, float], out_path: str | Path, *,
                       force: bool = False, model: RobotModel | None = None) -> list[OriginChange]:
    """Write :func:`chain_urdf_text` to ``out_path`` (atomic; an existing file only with ``force``,
    the input never; refused where the file's mesh paths would not resolve). Returns the changes."""
    src = Path(urdf_path)
    out = check_output_path(out_path, force=force, inputs=(src,), what="URDF")
    model = model if model is not None else load_urdf(src)
    _check_meshes_resolve(src, out, model)
    text, changes = chain_urdf_text(src, values, model=model)
    atomic_write(out, text)
    return changes
