"""A robot description's structure checked, and the serial chain chosen in it.

:func:`check_tree` validates what yourdfpy lets through (docs/robots.md): unique link and joint
names, joints naming existing links, one parent per link, exactly one root, no cycles, known
joint types, finite origins and axes, limits that make sense, geometry with positive sizes.
:func:`select_chain` picks the chain ``base`` -> ``tip`` (defaults: the root, and the only leaf
reached through movable joints). Every problem is one ArmtwinError naming the element.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from armtwin.errors import ArmtwinError

if TYPE_CHECKING:
    from .model import Geometry, Joint, Link

__all__ = ["ChainLayout", "check_tree", "select_chain"]

_TYPES = ("revolute", "continuous", "prismatic", "fixed")
_UNSUPPORTED = {"floating": "a free-flying base", "planar": "a planar joint"}


@dataclass(frozen=True)
class ChainLayout:
    """The chain in a checked tree: names of its joints (fixed ones too) and links, base to tip,
    and for every other link the chain link it rides on (``host``)."""

    root: str
    base: str
    tip: str
    chain_joints: tuple[str, ...]
    chain_links: tuple[str, ...]
    host: dict[str, str]


def _finite(values: object) -> bool:
    arr = np.asarray(values, dtype=float)
    return bool(np.all(np.isfinite(arr)))


def _check_geometry(g: "Geometry", what: str, where: str) -> None:
    if g.kind == "mesh":
        if g.mesh is None or not g.filename:
            raise ArmtwinError(f"{where}: {what} is a mesh without a file; expected <mesh filename=...>")
        sc = np.asarray(g.scale, dtype=float)
        if sc.shape != (3,) or not _finite(sc) or np.any(sc == 0) or np.any(np.abs(sc) > 1e6):
            raise ArmtwinError(f"{where}: {what} mesh scale must be 3 finite non-zero numbers; got {list(g.scale)}")
    else:
        need = {"box": 3, "cylinder": 2, "sphere": 1}.get(g.kind)
        if need is None:
            raise ArmtwinError(f"{where}: {what} has geometry {g.kind!r}; expected box, cylinder, sphere or mesh")
        dims = np.asarray(g.dims, dtype=float)
        if dims.shape != (need,) or not _finite(dims) or np.any(dims <= 0) or np.any(dims > 1e3):
            raise ArmtwinError(f"{where}: {what} {g.kind} dimensions must be {need} positive finite numbers (m); "
                               f"got {list(g.dims)}")
    if not (_finite(g.xyz) and _finite(g.rpy)):
        raise ArmtwinError(f"{where}: {what} origin must be finite; got xyz={list(g.xyz)} rpy={list(g.rpy)}")


def _check_joint(j: "Joint", where: str) -> None:
    name = f"joint {j.name!r}"
    if j.type in _UNSUPPORTED:
        raise ArmtwinError(f"{where}: {name} is {j.type} ({_UNSUPPORTED[j.type]}); armtwin models fixed-base serial "
                           f"arms: expected revolute, continuous, prismatic or fixed joints")
    if j.type not in _TYPES:
        raise ArmtwinError(f"{where}: {name} has type {j.type!r}; expected one of {', '.join(_TYPES)}")
    origin = np.asarray(j.origin, dtype=float)
    if origin.shape != (4, 4) or not _finite(origin):
        raise ArmtwinError(f"{where}: {name} origin must be finite numbers; got {origin.tolist()}")
    if np.any(np.abs(origin[:3, 3]) > 1e3):
        raise ArmtwinError(f"{where}: {name} origin xyz {origin[:3, 3].tolist()} m is implausible; expected "
                           f"values within 1000 m (is the file in millimetres?)")
    if not j.movable:
        return
    axis = np.asarray(j.axis, dtype=float)
    if axis.shape != (3,) or not _finite(axis) or not abs(float(np.linalg.norm(axis)) - 1.0) < 1e-9:
        raise ArmtwinError(f"{where}: {name} axis must be a finite non-zero vector (of unit length once "
                           f"normalised); got {axis.tolist()}")
    if not (math.isfinite(j.offset)):
        raise ArmtwinError(f"{where}: {name} offset must be finite; got {j.offset}")
    unit = "m" if j.type == "prismatic" else "rad"
    if j.type != "continuous":
        if not (math.isfinite(j.lower) and math.isfinite(j.upper)):
            raise ArmtwinError(f"{where}: {name} ({j.type}) needs finite <limit lower=... upper=...>; got "
                               f"lower={j.lower}, upper={j.upper}")
        if not j.lower < j.upper:
            raise ArmtwinError(f"{where}: {name} limits must have lower < upper; got lower={j.lower:g}, "
                               f"upper={j.upper:g} {unit}")
    if not (j.velocity > 0):
        raise ArmtwinError(f"{where}: {name} velocity limit must be > 0 {unit}/s; got {j.velocity}")
    if not (j.effort >= 0):
        raise ArmtwinError(f"{where}: {name} effort limit must be >= 0; got {j.effort}")


def check_tree(links: Sequence["Link"], joints: Sequence["Joint"], where: str) -> None:
    """Raise ArmtwinError unless ``links`` and ``joints`` form one checked tree (module docstring)."""
    if not links:
        raise ArmtwinError(f"{where}: the robot has no links; expected at least a base link")
    seen: set[str] = set()
    for lk in links:
        if not isinstance(lk.name, str) or not lk.name:
            raise ArmtwinError(f"{where}: a link has no name; expected <link name=...>")
        if lk.name in seen:
            raise ArmtwinError(f"{where}: two links are named {lk.name!r}; expected unique link names")
        seen.add(lk.name)
        for kind, elems in (("collision", lk.collisions), ("visual", lk.visuals)):
            for i, g in enumerate(elems):
                _check_geometry(g, f"link {lk.name!r} {kind} {i + 1}", where)
    jseen: set[str] = set()
    parent_of: dict[str, str] = {}
    for j in joints:
        if not isinstance(j.name, str) or not j.name:
            raise ArmtwinError(f"{where}: a joint has no name; expected <joint name=...>")
        if j.name in jseen:
            raise ArmtwinError(f"{where}: two joints are named {j.name!r}; expected unique joint names")
        jseen.add(j.name)
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in seen:
                raise ArmtwinError(f"{where}: joint {j.name!r} names {role} link {link!r}, which does not exist; "
                                   f"expected one of {', '.join(sorted(seen))}")
        if j.parent == j.child:
            raise ArmtwinError(f"{where}: joint {j.name!r} connects link {j.child!r} to itself")
        if j.child in parent_of:
            raise ArmtwinError(f"{where}: link {j.child!r} is the child of two joints ({parent_of[j.child]!r} and "
                               f"{j.name!r}); expected a tree: one parent joint per link")
        parent_of[j.child] = j.name
        _check_joint(j, where)
        if j.mimic is not None and j.mimic not in {k.name for k in joints}:
            raise ArmtwinError(f"{where}: joint {j.name!r} mimics joint {j.mimic!r}, which does not exist")
    roots = [lk.name for lk in links if lk.name not in parent_of]
    if len(roots) != 1:
        detail = f"{len(roots)}: {', '.join(roots)}" if roots else "none (the joints form a loop)"
        raise ArmtwinError(f"{where}: expected exactly one root link (a link that is no joint's child); got {detail}")
    # every link reachable from the root: no cycles hanging apart from the tree
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j.child)
    reached, stack = {roots[0]}, [roots[0]]
    while stack:
        for c in children.get(stack.pop(), []):
            if c not in reached:
                reached.add(c)
                stack.append(c)
    lost = [lk.name for lk in links if lk.name not in reached]
    if lost:
        raise ArmtwinError(f"{where}: links {', '.join(lost)} are not connected to the root {roots[0]!r} "
                           f"(their joints form a loop); expected a tree")


def select_chain(links: Sequence["Link"], joints: Sequence["Joint"], base: str | None, tip: str | None,
                 where: str) -> ChainLayout:
    """The chain ``base`` -> ``tip`` of a checked tree (module docstring for the defaults)."""
    names = [lk.name for lk in links]
    by_child = {j.child: j for j in joints}
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j.child)
    root = next(n for n in names if n not in by_child)
    for role, link in (("base", base), ("tip", tip)):
        if link is not None and link not in names:
            raise ArmtwinError(f"{where}: no link named {link!r} for the {role}; expected one of {', '.join(names)}")
    base = base if base is not None else root

    def path_up(link: str, stop: str) -> list[str] | None:
        """Joints from ``stop`` down to ``link`` (None: ``link`` is not below ``stop``)."""
        out: list[str] = []
        while link != stop:
            j = by_child.get(link)
            if j is None:
                return None
            out.append(j.name)
            link = j.parent
        return out[::-1]

    joint_by_name = {j.name: j for j in joints}
    if tip is None:
        below = _below(base, children)
        leaves = [n for n in names if n in below and n != base and not children.get(n)]
        moving = [n for n in leaves
                  if any(joint_by_name[k].movable for k in (path_up(n, base) or []))]
        if len(moving) != 1:
            if not moving:
                raise ArmtwinError(f"{where}: no movable joint below the base {base!r}; expected a serial arm "
                                   f"(revolute, continuous or prismatic joints)")
            raise ArmtwinError(f"{where}: several leaf links are reached through movable joints from {base!r}: "
                               f"{', '.join(moving)}; expected one: choose the tip link")
        tip = moving[0]
    chain = path_up(tip, base)
    if chain is None:
        raise ArmtwinError(f"{where}: the tip {tip!r} is not below the base {base!r}; expected a tip among "
                           f"{', '.join(n for n in names if n in _below(base, children) and n != base) or 'none'}")
    if not any(joint_by_name[k].movable for k in chain):
        raise ArmtwinError(f"{where}: no movable joint between {base!r} and {tip!r}; expected a chain with at least "
                           f"one revolute, continuous or prismatic joint")
    for k in chain:
        if joint_by_name[k].mimic is not None and joint_by_name[k].movable:
            raise ArmtwinError(f"{where}: joint {k!r} on the chain mimics {joint_by_name[k].mimic!r}; armtwin drives "
                               f"every chain joint on its own: expected no <mimic> between {base!r} and {tip!r}")
    chain_links = (base, *(joint_by_name[k].child for k in chain))
    on_chain = set(chain_links)
    host: dict[str, str] = {}
    for n in names:
        if n in on_chain:
            continue
        cur: str | None = n
        while cur is not None and cur not in on_chain:
            j = by_child.get(cur)
            cur = None if j is None else j.parent
        host[n] = cur if cur is not None else base
    return ChainLayout(root, base, tip, tuple(chain), chain_links, host)


def _below(link: str, children: dict[str, list[str]]) -> set[str]:
    out, stack = {link}, [link]
    while stack:
        for c in children.get(stack.pop(), []):
            out.add(c)
            stack.append(c)
    return out
