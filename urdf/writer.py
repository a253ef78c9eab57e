"""URDF text from a parameter set: deterministic, primitive collision shapes, a ``tcp`` link.

Length parameters live in joint origins only (each family's module gives them, see
docs/kinematics.md), so the identifier can rewrite them without touching anything else.
Collision shapes follow the lengths (the family's ``link_shapes``): links are cylinders between
joints, the gripper is a box that ends at the TCP.

Text from the parameter set (its name) appears only as an XML attribute value, escaped, with the
characters XML 1.0 cannot carry at all (NUL and other control characters) replaced by U+FFFD; the
header comment carries numbers and names that cannot end the comment.

The robot also carries MuJoCo's ``<mujoco><compiler fusestatic="false"/></mujoco>`` element
(:data:`MUJOCO_ELEMENT`): MuJoCo fuses bodies attached by fixed joints into their parent by
default, which would remove the ``tcp`` frame; ROS's urdfdom (``check_urdf``), PyBullet and
yourdfpy ignore the element.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, cast
from xml.sax.saxutils import quoteattr

from armtwin.errors import ArmtwinError

from .shapes import Shape

if TYPE_CHECKING:
    from .model import RobotModel
    from .params import ParameterSet

COLORS = {
    "base": (0.25, 0.25, 0.28, 1.0),
    "link": (0.85, 0.45, 0.1, 1.0),
    "joint": (0.15, 0.15, 0.15, 1.0),
    "gripper": (0.2, 0.45, 0.8, 1.0),
}
#: MuJoCo's URDF extension: keep bodies on fixed joints (the ``tcp`` link) as bodies of their own
MUJOCO_ELEMENT = '<mujoco><compiler fusestatic="false" discardvisual="false"/></mujoco>'


def _f(x: float) -> str:
    x = float(x)
    if x == 0.0:
        return "0"
    return repr(x)


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _comment_safe(text: str) -> str:
    """``text`` reduced to characters that cannot end (or break) an XML comment."""
    return re.sub(r"-{2,}", "-", re.sub(r"[^A-Za-z0-9_.+ -]", "_", text)).strip("-") or "_"


_XML_INVALID = re.compile("[^\t\n\r\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


#: PyBullet copies the robot name into a fixed buffer (it crashes on ~1000 bytes); parameter sets
#: allow 200 characters, and the writer never emits more than this many
MAX_ROBOT_NAME_CHARS = 200


def xml_attr(text: str, max_chars: int | None = None) -> str:
    """``text`` as a quoted XML attribute value: ``& < > "`` and newlines escaped, characters
    that XML 1.0 forbids even as references replaced by U+FFFD, cut to ``max_chars``."""
    text = _XML_INVALID.sub("\ufffd", str(text))
    return quoteattr(text[:max_chars] if max_chars is not None else text)


def geometry_xml(shape: Shape) -> str:
    if shape.kind == "cylinder":
        return f'<cylinder radius="{_f(shape.dims[0])}" length="{_f(shape.dims[1])}"/>'
    if shape.kind == "box":
        return f'<box size="{_v(*shape.dims)}"/>'
    return f'<sphere radius="{_f(shape.dims[0])}"/>'


def link_shapes(ps: "ParameterSet") -> dict[str, Shape]:
    """The collision (and visual) primitive of every link, in that link's frame."""
    return ps.family.link_shapes(ps.lengths, ps.geometry)


def joint_origins(ps: "ParameterSet") -> dict[str, tuple[float, float, float]]:
    """Joint origin translations (parent frame), the only place the lengths appear."""
    return ps.family.joint_origins(ps.lengths)


def _link_xml(name: str, shape: Shape, density: float, color: str) -> list[str]:
    mass = max(density * shape.volume(), 1e-3)
    ixx, iyy, izz = shape.inertia(mass)
    origin = f'<origin xyz="{_v(*shape.xyz)}" rpy="{_v(*shape.rpy)}"/>'
    geom = geometry_xml(shape)
    return [
        f"  <link name={xml_attr(name)}>",
        "    <inertial>",
        f"      {origin}",
        f'      <mass value="{_f(mass)}"/>',
        f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>',
        "    </inertial>",
        "    <visual>",
        f"      {origin}",
        f"      <geometry>{geom}</geometry>",
        f'      <material name="{color}"/>',
        "    </visual>",
        "    <collision>",
        f"      {origin}",
        f"      <geometry>{geom}</geometry>",
        "    </collision>",
        "  </link>",
    ]


def _link_color(model: "RobotModel", name: str) -> str:
    """The material of a link: the base's, the gripper's (the tip), the first link's (a joint
    housing) or an arm link's."""
    chain = model.chain_links
    if name == chain[0]:
        return "base"
    if name == chain[-1]:
        return "gripper"
    return "joint" if name == chain[1] else "link"


def _primitive(model: "RobotModel", link_name: str) -> Shape:
    """The one primitive of a family link (the writer emits nothing else)."""
    link = model.link(link_name)
    if len(link.collisions) != 1 or link.collisions[0].kind == "mesh":
        raise ArmtwinError(f"{model.name}: link {link_name!r} has {len(link.collisions)} collision elements; the "
                           "URDF writer expects exactly one primitive per family link")
    g = link.collisions[0]
    return Shape(g.kind, g.dims, g.xyz, g.rpy)


def urdf_text(ps: "ParameterSet") -> str:
    """The URDF of ``ps`` as text; the same parameter set always gives byte-identical text.

    The chain comes from the parameter set's model (:meth:`RobotModel.from_params`): every joint
    of the family, base to tip, then the fixed ``tcp_joint``. A family whose joints the model
    cannot describe (names, axes or origins missing) raises ArmtwinError: never a shorter URDF.
    """
    from .model import RobotModel

    fam = ps.family
    model = RobotModel.from_params(ps)
    if model.nq != fam.n_joints:
        raise ArmtwinError(f"{ps.name}: the model has {model.nq} joints but family {fam.name!r} has "
                           f"{fam.n_joints}; expected every family joint on the chain")
    density = float(cast(float, ps.geometry["density"]))
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- generated by armtwin from parameter set {_comment_safe(ps.name)} ({_comment_safe(fam.name)});"
        f" lengths: {', '.join(f'{k}={_f(v)}' for k, v in ps.lengths.items())} -->",
        f"<robot name={xml_attr(ps.name, MAX_ROBOT_NAME_CHARS)}>",
        f"  {MUJOCO_ELEMENT}",
    ]
    for cname, rgba in COLORS.items():
        lines.append(f'  <material name="{cname}"><color rgba="{_v(*rgba)}"/></material>')
    for link in model.chain_links:
        lines += _link_xml(link, _primitive(model, link), density, _link_color(model, link))
    for joint in model.chain:
        head = [
            f'  <joint name={xml_attr(joint.name)} type="{joint.type}">',
            f"    <parent link={xml_attr(joint.parent)}/>",
            f"    <child link={xml_attr(joint.child)}/>",
            f'    <origin xyz="{_v(*joint.xyz)}" rpy="{_v(*joint.rpy)}"/>',
        ]
        if joint.movable:
            head += [
                f'    <axis xyz="{_v(*joint.axis)}"/>',
                f'    <limit lower="{_f(joint.lower)}" upper="{_f(joint.upper)}" '
                f'effort="{_f(joint.effort)}" velocity="{_f(joint.velocity)}"/>',
            ]
        lines += head + ["  </joint>"]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
