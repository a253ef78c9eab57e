"""URDF text from a parameter set: deterministic, primitive collision shapes, a ``tcp`` link.

Length parameters live in joint origins only (see docs/architecture.md), so the identifier
can rewrite them without touching anything else:

- ``rrr``: joint1 (0, 0, 0) about +z; joint2 (0, -o1, l1) about (0, -1, 0);
  joint3 (l2, 0, 0) about (0, -1, 0); tcp_joint (l3, 0, 0).
- ``rrp``: joint1 (l1, 0, 0) about +z; joint2 (l2, 0, 0) about +z;
  joint3 prismatic (l3, 0, 0) along +z; tcp_joint (0, 0, l4).

Collision shapes follow the lengths: links are cylinders between joints, the base is a
cylinder about z (so the rrr arm's self-collision does not depend on joint 1), the gripper is a
box that ends at the TCP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

if TYPE_CHECKING:
    from .params import ParameterSet

HALF_PI = math.pi / 2

COLORS = {
    "base": (0.25, 0.25, 0.28, 1.0),
    "link": (0.85, 0.45, 0.1, 1.0),
    "joint": (0.15, 0.15, 0.15, 1.0),
    "gripper": (0.2, 0.45, 0.8, 1.0),
}
LINK_COLORS = {"base_link": "base", "link1": "joint", "link2": "link", "link3": "link", "tcp": "gripper"}


def _f(x: float) -> str:
    x = float(x)
    if x == 0.0:
        return "0"
    return repr(x)


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


@dataclass(frozen=True)
class Shape:
    """A primitive: kind 'cylinder' (radius, length along local z), 'box' (size) or 'sphere'."""

    kind: str
    dims: tuple[float, ...]
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def geometry_xml(self) -> str:
        if self.kind == "cylinder":
            return f'<cylinder radius="{_f(self.dims[0])}" length="{_f(self.dims[1])}"/>'
        if self.kind == "box":
            return f'<box size="{_v(*self.dims)}"/>'
        return f'<sphere radius="{_f(self.dims[0])}"/>'

    def volume(self) -> float:
        if self.kind == "cylinder":
            r, h = self.dims
            return math.pi * r * r * h
        if self.kind == "box":
            a, b, c = self.dims
            return a * b * c
        return 4.0 / 3.0 * math.pi * self.dims[0] ** 3

    def inertia(self, m: float) -> tuple[float, float, float]:
        """Principal moments (ixx, iyy, izz) in the shape's own frame."""
        if self.kind == "cylinder":
            r, h = self.dims
            ixx = m * (3 * r * r + h * h) / 12.0
            return ixx, ixx, m * r * r / 2.0
        if self.kind == "box":
            a, b, c = self.dims
            return m * (b * b + c * c) / 12.0, m * (a * a + c * c) / 12.0, m * (a * a + b * b) / 12.0
        i = 2.0 / 5.0 * m * self.dims[0] ** 2
        return i, i, i


def _rod_x(start: float, end: float, radius: float) -> Shape:
    """A cylinder along local x from ``start`` to ``end``."""
    length = max(end - start, 1e-3)
    return Shape("cylinder", (radius, length), ((start + end) / 2.0, 0.0, 0.0), (0.0, HALF_PI, 0.0))


def _rod_z(start: float, end: float, radius: float) -> Shape:
    length = max(end - start, 1e-3)
    return Shape("cylinder", (radius, length), (0.0, 0.0, (start + end) / 2.0))


def link_shapes(ps: "ParameterSet") -> dict[str, Shape]:
    """The collision (and visual) primitive of every link, in that link's frame."""
    g = ps.geometry
    L = ps.lengths
    br, bh = float(g["base_radius"]), float(g["base_height"])
    r1, r2, r3 = (float(v) for v in g["link_radius"])
    gx, gy, gz = (float(v) for v in g["gripper_size"])
    if ps.family.name == "rrr":
        turret_top = max(L["l1"] - r2, bh + 1e-3)
        return {
            "base_link": _rod_z(0.0, bh, br),
            "link1": _rod_z(bh, turret_top, r1),
            "link2": _rod_x(0.0, L["l2"], r2),
            "link3": _rod_x(0.0, max(L["l3"] - gx, 1e-3), r3),
            "tcp": Shape("box", (gx, gy, gz), (-gx / 2.0, 0.0, 0.0)),
        }
    # rrp: a column under the base frame, two horizontal links, a vertical slider rod.
    l4 = L["l4"]
    rod_lo, rod_hi = (l4 + gz, 0.0) if l4 + gz < 0.0 else (0.0, max(l4, 0.0) + 1e-3)
    return {
        "base_link": _rod_z(-bh, 0.0, br),
        "link1": _rod_x(0.0, L["l2"], r1),
        "link2": _rod_x(0.0, L["l3"], r2),
        "link3": _rod_z(rod_lo, rod_hi, r3),
        "tcp": Shape("box", (gx, gy, gz), (0.0, 0.0, gz / 2.0 if l4 < 0 else -gz / 2.0)),
    }


def joint_origins(ps: "ParameterSet") -> dict[str, tuple[float, float, float]]:
    """Joint origin translations (parent frame), the only place the lengths appear."""
    L = ps.lengths
    if ps.family.name == "rrr":
        return {
            "joint1": (0.0, 0.0, 0.0),
            "joint2": (0.0, -L["o1"], L["l1"]),
            "joint3": (L["l2"], 0.0, 0.0),
            "tcp_joint": (L["l3"], 0.0, 0.0),
        }
    return {
        "joint1": (L["l1"], 0.0, 0.0),
        "joint2": (L["l2"], 0.0, 0.0),
        "joint3": (L["l3"], 0.0, 0.0),
        "tcp_joint": (0.0, 0.0, L["l4"]),
    }


def _link_xml(name: str, shape: Shape, density: float) -> list[str]:
    mass = max(density * shape.volume(), 1e-3)
    ixx, iyy, izz = shape.inertia(mass)
    origin = f'<origin xyz="{_v(*shape.xyz)}" rpy="{_v(*shape.rpy)}"/>'
    geom = shape.geometry_xml()
    return [
        f'  <link name="{name}">',
        "    <inertial>",
        f"      {origin}",
        f'      <mass value="{_f(mass)}"/>',
        f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>',
        "    </inertial>",
        "    <visual>",
        f"      {origin}",
        f"      <geometry>{geom}</geometry>",
        f'      <material name="{LINK_COLORS[name]}"/>',
        "    </visual>",
        "    <collision>",
        f"      {origin}",
        f"      <geometry>{geom}</geometry>",
        "    </collision>",
        "  </link>",
    ]


def urdf_text(ps: "ParameterSet") -> str:
    """The URDF of ``ps`` as text; the same parameter set always gives byte-identical text."""
    fam = ps.family
    shapes = link_shapes(ps)
    origins = joint_origins(ps)
    density = float(ps.geometry["density"])
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- generated by armtwin from parameter set {ps.name} ({fam.name});"
        f" lengths: {', '.join(f'{k}={_f(v)}' for k, v in ps.lengths.items())} -->",
        f"<robot name={quoteattr(ps.name)}>",
    ]
    for cname, rgba in COLORS.items():
        lines.append(f'  <material name="{cname}"><color rgba="{_v(*rgba)}"/></material>')
    for link in ("base_link", "link1", "link2", "link3", "tcp"):
        lines += _link_xml(link, shapes[link], density)
    chain = [("joint1", "base_link", "link1"), ("joint2", "link1", "link2"), ("joint3", "link2", "link3")]
    for j, (jname, parent, child) in enumerate(chain):
        jtype = fam.joint_types[j]
        lines += [
            f'  <joint name="{jname}" type="{jtype}">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{_v(*origins[jname])}" rpy="0 0 0"/>',
            f'    <axis xyz="{_v(*fam.joint_axes[j])}"/>',
            f'    <limit lower="{_f(ps.lower[j])}" upper="{_f(ps.upper[j])}" '
            f'effort="{_f(ps.effort[j])}" velocity="{_f(ps.velocity[j])}"/>',
            "  </joint>",
        ]
    lines += [
        '  <joint name="tcp_joint" type="fixed">',
        '    <parent link="link3"/>',
        '    <child link="tcp"/>',
        f'    <origin xyz="{_v(*origins["tcp_joint"])}" rpy="0 0 0"/>',
        "  </joint>",
        "</robot>",
    ]
    return "\n".join(lines) + "\n"
