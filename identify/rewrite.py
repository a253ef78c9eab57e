"""Rewriting a robot description with identified lengths.

``rewrite_urdf`` edits an existing URDF with yourdfpy (conventions of docs/architecture.md: the
lengths live in joint origins, and the generated link shapes follow them). Only the origin
components that carry a length are changed; the rest of each origin (e.g. a rotation) stays as
it was. Given the parameter set's collision ``geometry``, every link shape armtwin generated for
the old lengths (recognised by its kind, size and pose; the old lengths are read back from the
joint origins) is replaced by the shape for the new lengths, with its mass properties — so the
corrected twin does not collide with links sized for the wrong lengths — while shapes the user
added are kept as they are, like names and limits, and so is a ``<mujoco>`` element (the
compiler options armtwin's writer emits so that MuJoCo keeps the ``tcp`` frame). ``write_params`` writes the updated
parameter-set TOML. Both write atomically and refuse to overwrite an existing file (in
particular the input) unless ``force``.
"""
from __future__ import annotations

import io
import os

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write, check_output_path

__all__ = ["format_changes", "identified_params", "length_components", "rewrite_urdf", "urdf_with_lengths",
           "write_params"]


def _origins(family, lengths) -> dict[str, tuple[float, float, float]]:
    return family.joint_origins(dict(lengths))


def length_components(family) -> dict[str, list[int]]:
    """joint name -> indices (0=x, 1=y, 2=z) of its origin that depend on the lengths."""
    a = _origins(family, {k: 0.1 + 0.01 * i for i, k in enumerate(family.param_names)})
    b = _origins(family, {k: 0.3 + 0.02 * i for i, k in enumerate(family.param_names)})
    return {j: [i for i in range(3) if a[j][i] != b[j][i]] for j in a if a[j] != b[j]}


def _load(urdf_text_or_path):
    import yourdfpy
    src = os.fspath(urdf_text_or_path) if isinstance(urdf_text_or_path, os.PathLike) \
        else urdf_text_or_path
    if isinstance(src, bytes):
        src = src.decode("utf-8")
    is_text = isinstance(src, str) and src.lstrip().startswith("<")
    if not is_text and not os.path.isfile(src):
        raise ArmtwinError(f"{src}: no such URDF file; expected a URDF path or URDF text")
    try:
        handle = io.BytesIO(src.encode("utf-8")) if is_text else src
        return yourdfpy.URDF.load(handle, build_scene_graph=False, load_meshes=False,
                                  load_collision_meshes=False)
    except ArmtwinError:
        raise
    except Exception as exc:  # yourdfpy / lxml raise many kinds
        where = "the URDF text" if is_text else src
        raise ArmtwinError(f"{where}: cannot parse the URDF ({exc}); expected a valid "
                           f"URDF document") from None


def urdf_with_lengths(urdf_text_or_path, family, lengths, *, geometry=None, name: str | None = None,
                      density: float | None = None) -> tuple[str, list[tuple]]:
    """URDF text with ``lengths`` (dict name -> m) placed in the joint origins and, given the
    parameter set's ``geometry``, in the generated link shapes (see the module docstring);
    ``name`` renames the robot.

    Returns ``(xml_text, changes)`` with ``changes`` a list of
    ``(joint, axis, old, new)`` for every origin component whose value changed, and
    ``(link, "shape", old dims, new dims)`` for every generated shape that was resized.
    """
    import lxml.etree as etree

    names = tuple(family.param_names)
    missing = [k for k in names if k not in lengths]
    if missing:
        raise ArmtwinError(f"lengths lack {', '.join(missing)}; expected all of "
                           f"{', '.join(names)}")
    vals = {k: float(lengths[k]) for k in names}
    if not all(np.isfinite(v) for v in vals.values()):
        raise ArmtwinError(f"lengths must be finite; got {vals}")
    robot = _load(urdf_text_or_path)
    target = _origins(family, vals)
    comps = length_components(family)
    changes = []
    old_lengths = _lengths_from_origins(robot, family, comps) if geometry is not None else None
    for joint, idx in comps.items():
        if joint not in robot.joint_map:
            raise ArmtwinError(
                f"the URDF has no joint {joint!r}; expected armtwin's {family.name} conventions "
                f"(joints {', '.join(sorted(comps))}, see docs/architecture.md)")
        j = robot.joint_map[joint]
        origin = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
        for i in idx:
            old = float(origin[i, 3])
            new = float(target[joint][i])
            if old != new:
                changes.append((joint, "xyz"[i], old, new))
            origin[i, 3] = new
        j.origin = origin
    if old_lengths is not None and geometry is not None:
        dens = float(geometry.get("density", 1000.0)) if density is None else float(density)
        changes += _resize_shapes(robot, family, old_lengths, vals, geometry, dens)
    if name:
        robot.robot.name = str(name)
    tree = robot.write_xml()
    for k, element in enumerate(_mujoco_elements(urdf_text_or_path)):   # yourdfpy drops them
        tree.getroot().insert(k, element)
    xml = etree.tostring(tree, xml_declaration=True, pretty_print=True, encoding="utf-8").decode("utf-8")
    return xml, changes


def _mujoco_elements(urdf_text_or_path) -> list:
    """The ``<mujoco>`` children of the source URDF's ``<robot>`` (lxml elements; [] if none)."""
    import lxml.etree as etree

    src = os.fspath(urdf_text_or_path) if isinstance(urdf_text_or_path, os.PathLike) else urdf_text_or_path
    if isinstance(src, str):
        src = src.encode("utf-8") if src.lstrip().startswith("<") else open(src, "rb").read()
    try:
        root = etree.fromstring(src, etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError:        # _load parsed it already; nothing to carry over otherwise
        return []
    found = [el for el in root if el.tag == "mujoco"]
    for el in found:
        for node in el.iter():                  # whitespace would switch lxml's pretty-printing off
            node.tail = None if node is el or not (node.tail or "").strip() else node.tail
            node.text = node.text if (node.text or "").strip() else None
    return found


def _lengths_from_origins(robot, family, comps) -> dict[str, float] | None:
    """The lengths the URDF's joint origins encode (the origins are affine in the lengths), or
    None when no lengths reproduce them (not armtwin's skeleton)."""
    names = tuple(family.param_names)
    base = _origins(family, {k: 0.0 for k in names})
    cols = []
    for k in names:
        o = _origins(family, {n: (1.0 if n == k else 0.0) for n in names})
        cols.append([o[j][i] - base[j][i] for j, idx in comps.items() for i in idx])
    A = np.array(cols).T
    got = []
    for j, idx in comps.items():
        if j not in robot.joint_map:
            return None
        origin = robot.joint_map[j].origin
        origin = np.eye(4) if origin is None else np.asarray(origin, dtype=float)
        got.extend(float(origin[i, 3]) - base[j][i] for i in idx)
    sol, *_ = np.linalg.lstsq(A, np.array(got), rcond=None)
    if np.abs(A @ sol - np.array(got)).max() > 1e-9:
        return None
    return dict(zip(names, map(float, sol)))


def _shape_pose(shape) -> np.ndarray:
    """The 4 x 4 pose of a family shape in its link's frame (URDF rpy: R = Rz(y) Ry(p) Rx(r))."""
    r, p, y = shape.rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    T = np.eye(4)
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = shape.xyz
    return T


def _dims(geometry) -> tuple[str, tuple[float, ...]] | None:
    if geometry is None:
        return None
    if geometry.cylinder is not None:
        return "cylinder", (float(geometry.cylinder.radius), float(geometry.cylinder.length))
    if geometry.box is not None:
        return "box", tuple(float(v) for v in geometry.box.size)
    if geometry.sphere is not None:
        return "sphere", (float(geometry.sphere.radius),)
    return None


def _is_shape(element_origin, geometry, shape, tol=1e-7) -> bool:
    got = _dims(geometry)
    if got is None or got[0] != shape.kind or len(got[1]) != len(shape.dims):
        return False
    origin = np.eye(4) if element_origin is None else np.asarray(element_origin, dtype=float)
    return bool(np.allclose(got[1], shape.dims, atol=tol) and np.allclose(origin, _shape_pose(shape), atol=tol))


def _set_geometry(geometry, shape) -> None:
    if shape.kind == "cylinder":
        geometry.cylinder.radius, geometry.cylinder.length = shape.dims
    elif shape.kind == "box":
        geometry.box.size = np.array(shape.dims, dtype=float)
    else:
        geometry.sphere.radius = shape.dims[0]


def _resize_shapes(robot, family, old, new, geometry, density) -> list[tuple]:
    """Replace every generated shape of the old lengths by the new lengths' (see the module docstring)."""
    old_shapes = family.link_shapes(old, geometry)
    new_shapes = family.link_shapes(new, geometry)
    changes = []
    for link_name, was in old_shapes.items():
        link = robot.link_map.get(link_name)
        now = new_shapes[link_name]
        if link is None or (was == now):
            continue
        resized = False
        for element in list(link.visuals) + list(link.collisions):
            if _is_shape(element.origin, element.geometry, was):
                _set_geometry(element.geometry, now)
                element.origin = _shape_pose(now)
                resized = True
        inertial = link.inertial
        if resized and inertial is not None and inertial.origin is not None and \
                np.allclose(np.asarray(inertial.origin, float), _shape_pose(was), atol=1e-7):
            mass = max(density * now.volume(), 1e-3)
            inertial.origin = _shape_pose(now)
            inertial.mass = mass
            inertial.inertia = np.diag(now.inertia(mass))
        if resized:
            changes.append((link_name, "shape", tuple(was.dims), tuple(now.dims)))
    return changes


def rewrite_urdf(urdf_text_or_path, family, lengths, out_path, *, force=False, geometry=None,
                 name: str | None = None) -> list[tuple]:
    """Write the URDF with ``lengths`` in its joint origins (and, given ``geometry``, its
    generated link shapes) to ``out_path`` (atomic); ``name`` renames the robot.

    Returns the changes (see :func:`urdf_with_lengths`). Raises ArmtwinError (and writes nothing)
    if ``out_path`` exists — the input included — without ``force``, or the URDF does not
    follow armtwin's conventions.
    """
    out = check_output_path(out_path, force=force, inputs=(urdf_text_or_path,), what="URDF")
    xml, changes = urdf_with_lengths(urdf_text_or_path, family, lengths, geometry=geometry, name=name)
    atomic_write(out, xml)
    return changes


def identified_params(ps, lengths, *, offsets=None, name: str | None = None, covariance=None):
    """``ps`` with identified ``lengths`` (dict name -> m) and, from the nonlinear method, joint
    zero ``offsets`` (``{"q1": ..}``, rad or m) folded into the mapping: the true model joint is
    the measured one plus the offset, so ``mapping.offset`` grows by it. ``name`` defaults to
    ``<name>-identified``, so a corrected set is never mistaken for the nominal one.
    ``covariance`` (m^2, the family's parameter order; an ``Identification``'s) becomes the
    set's ``[uncertainty]``; without it the set carries none (the old one described the old lengths)."""
    from armtwin.errors import ArmtwinError
    from armtwin.urdf import LengthUncertainty

    names = tuple(ps.family.param_names)
    try:
        new = ps.with_lengths({k: float(lengths[k]) for k in names},
                              name=name or (ps.name if ps.name.endswith("-identified") else f"{ps.name}-identified"))
        new = new.with_uncertainty(None if covariance is None else LengthUncertainty(names, np.array(covariance, float)))
        if offsets:
            dq = np.array([float(offsets.get(f"q{j + 1}", 0.0)) for j in range(ps.family.n_joints)])
            new = new.with_mapping(offset=ps.mapping_offset + dq)
    except ArmtwinError as exc:
        detail = str(exc).split(": ", 1)[1] if str(exc).startswith(str(ps.source)) else str(exc)
        raise ArmtwinError(f"the identified lengths of {ps.name} make no valid parameter set ({detail}); expected "
                           "measurements that pin the lengths down: more poses, spread over the joint ranges "
                           "(armtwin suggest-poses)") from None
    return new


def write_params(ps, lengths, out_path, *, force=False, offsets=None, name: str | None = None, inputs=(),
                 covariance=None) -> str:
    """Write :func:`identified_params` as TOML to ``out_path`` (atomic); returns the text."""
    out = check_output_path(out_path, force=force, inputs=(getattr(ps, "source", None), *inputs),
                            what="parameter set")
    text = identified_params(ps, lengths, offsets=offsets, name=name, covariance=covariance).to_toml()
    atomic_write(out, text)
    return text


def format_changes(nominal: dict, fitted: dict) -> list[str]:
    """Lines ``name: old -> new (delta)`` for every length whose value changed."""
    lines = []
    for k, new in fitted.items():
        old = nominal.get(k)
        if old is None or old != new:
            d = "" if old is None else f" ({(new - old) * 1000:+.3f} mm)"
            lines.append(f"  {k}: {'?' if old is None else f'{old:.6f}'} -> {new:.6f} m{d}")
    return lines
