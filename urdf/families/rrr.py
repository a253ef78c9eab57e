"""The ``rrr`` family: the HEBI X-series arm of the paper (robot 1), three revolute joints —
yaw about +z at the base, then two parallel pitch joints about (0, -1, 0).

Parameters ``l1, l2, l3, o1`` (m), joints ``q = (t1, t2, t3)`` (rad)::

    r     = l2*cos(t2) + l3*cos(t2 + t3)
    TCP_x = r*cos(t1) + o1*sin(t1)
    TCP_y = r*sin(t1) - o1*cos(t1)
    TCP_z = l1 + l2*sin(t2) + l3*sin(t2 + t3)

URDF skeleton: joint1 (0, 0, 0) about +z; joint2 (0, -o1, l1) about (0, -1, 0); joint3 (l2, 0, 0)
about (0, -1, 0); tcp_joint (l3, 0, 0). See ``docs/kinematics.md``.
"""

from __future__ import annotations

import numpy as np

from ..shapes import box, rod_x, rod_z
from .base import DemoDefaults, Family, Invariant, PerPoint, TaskDefaults


def _tcp(t1, t2, t3, l1, l2, l3, o1):
    import sympy as sp

    r = l2 * sp.cos(t2) + l3 * sp.cos(t2 + t3)
    return [r * sp.cos(t1) + o1 * sp.sin(t1), r * sp.sin(t1) - o1 * sp.cos(t1), l1 + l2 * sp.sin(t2) + l3 * sp.sin(t2 + t3)]


def _origins(L):
    return {"joint1": (0.0, 0.0, 0.0), "joint2": (0.0, -L["o1"], L["l1"]), "joint3": (L["l2"], 0.0, 0.0),
            "tcp_joint": (L["l3"], 0.0, 0.0)}


def _shapes(L, g):
    """A base cylinder about z (so self-collision does not depend on joint 1), a turret up to the
    shoulder, two links along x and a gripper box that ends at the TCP."""
    br, bh = float(g["base_radius"]), float(g["base_height"])
    r1, r2, r3 = (float(v) for v in g["link_radius"])
    gx, gy, gz = (float(v) for v in g["gripper_size"])
    return {
        "base_link": rod_z(0.0, bh, br),
        "link1": rod_z(bh, max(L["l1"] - r2, bh + 1e-3), r1),
        "link2": rod_x(0.0, L["l2"], r2),
        "link3": rod_x(0.0, max(L["l3"] - gx, 1e-3), r3),
        "tcp": box((gx, gy, gz), (-gx / 2.0, 0.0, 0.0)),
    }


def _camera(L):
    reach = L["l2"] + L["l3"]
    return {"target": (0.1 * reach, 0.0, L["l1"] * 0.8), "distance": 2.0 * reach, "yaw": 50.0, "pitch": -28.0}


UP, PITCH = (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)

FAMILY = Family(
    name="rrr", description="three revolute joints (HEBI X-series): yaw, then two parallel pitch joints",
    param_names=("l1", "l2", "l3", "o1"), signed_params=frozenset({"o1"}),
    joint_types=("revolute",) * 3, joint_axes=(UP, PITCH, PITCH),
    expr_fn=_tcp, origins_fn=_origins, shapes_fn=_shapes, camera_fn=_camera, default_scene="default-rrr",
    # eq. 5: o1 = x sin(t1) - y cos(t1), then rows [TCP_x, TCP_x(0,0,0), TCP_z] for l1, l2, l3
    per_point=PerPoint(3, lambda q: np.array([np.sin(q[0]), -np.cos(q[0]), 0.0]), (0, "zero", 2)),
    invariant=Invariant(lambda q, tcp: tcp[:, 0] * np.sin(q[:, 0]) - tcp[:, 1] * np.cos(q[:, 0]),
                        "o1 = x sin(q1) - y cos(q1)", "y"),
    demo=DemoDefaults(
        deviation={"l2": +0.025, "l3": -0.02},
        targets=((0.30, -0.12, 0.06), (0.10, 0.32, 0.10), (0.36, 0.02, 0.20), (0.05, -0.30, 0.12)),
        bins=(41, 31, 41),
    ),
    tasks=TaskDefaults(goal=(0.3, 0.0, 0.2), pick=(0.3, -0.1, 0.1), place=(0.15, 0.3, 0.15),
                        tolerance=0.03, held_radius=0.02),
    # the paper's Table 1: the average deviation of lengths derived from simulated operation
    paper_deviation="robot 1: 0.035-0.25 %",
)
