"""A family parameter set as links and joints (what :meth:`RobotModel.from_params` and the URDF
writer build on): ``base_link -joint1- link1 ... -jointN- linkN -tcp_joint- tcp`` with the family's
joint names, types, axes, origins and primitives, and the set's limits.

A family that does not describe every joint (names, axes or origins missing for some) is an
error, never a shorter chain.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from armtwin.errors import ArmtwinError

from .model import Geometry, Joint, Link
from .transforms import transform

if TYPE_CHECKING:
    from .params import ParameterSet

__all__ = ["TCP_JOINT", "family_links_joints"]

#: the fixed joint from the last link to the TCP in every family's URDF
TCP_JOINT = "tcp_joint"


def family_links_joints(ps: "ParameterSet") -> tuple[list[Link], list[Joint]]:
    """The links (base to tcp) and joints (joint1..N, tcp_joint) of ``ps``."""
    fam = ps.family
    n = fam.n_joints
    what = f"family {fam.name!r} ({n} joints: {', '.join(fam.joint_types)})"
    if len(fam.joint_names) != n or len(set(fam.joint_names)) != n:
        raise ArmtwinError(f"{what} names {len(fam.joint_names)} distinct joints ({', '.join(fam.joint_names)}); "
                           f"expected joint_names with one name per joint")
    if len(fam.joint_axes) != n:
        raise ArmtwinError(f"{what} gives {len(fam.joint_axes)} joint axes; expected one per joint")
    links = fam.link_names
    origins = fam.joint_origins(ps.lengths)
    wanted = (*fam.joint_names, TCP_JOINT)
    missing = [k for k in wanted if k not in origins]
    extra = [k for k in origins if k not in wanted]
    if missing or extra:
        detail = (f"no origin for {', '.join(missing)}" if missing else "") + \
                 ("; " if missing and extra else "") + (f"origins for unknown joints {', '.join(extra)}" if extra else "")
        raise ArmtwinError(f"{what}: {detail}; expected origins for exactly {', '.join(wanted)}")
    shapes = fam.link_shapes(ps.lengths, ps.geometry)
    lost = [k for k in links if k not in shapes]
    if lost:
        raise ArmtwinError(f"{what}: no shape for link(s) {', '.join(lost)}; expected shapes for {', '.join(links)}")
    out_links = []
    for name in links:
        s = shapes[name]
        g = Geometry(s.kind, tuple(float(v) for v in s.dims), _vec3(s.xyz), _vec3(s.rpy))
        out_links.append(Link(name, collisions=(g,), visuals=(g,)))
    joints = []
    for j, name in enumerate(fam.joint_names):
        axis = np.asarray(fam.joint_axes[j], dtype=float)
        norm = float(np.linalg.norm(axis))
        joints.append(Joint(
            name, fam.joint_types[j], links[j], links[j + 1], transform(origins[name]),
            axis / norm if norm > 0 else axis, float(ps.lower[j]), float(ps.upper[j]),
            float(ps.velocity[j]), float(ps.effort[j])))
    joints.append(Joint(TCP_JOINT, "fixed", links[n], links[n + 1], transform(origins[TCP_JOINT])))
    return out_links, joints


def _vec3(v: tuple[float, ...]) -> tuple[float, float, float]:
    a, b, c = (float(x) for x in v)
    return (a, b, c)
