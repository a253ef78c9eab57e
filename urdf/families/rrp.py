"""The ``rrp`` family: the Makeblock smart-servo arm of the paper (robot 2), two revolute joints
about +z and a linear axis along +z.

Parameters ``l1, l2, l3, l4`` (m; ``l4`` may be negative: the TCP hangs below the base frame),
joints ``q = (t1, t2, d3)`` (rad, rad, m)::

    TCP_x = l1 + l2*cos(t1) + l3*cos(t1 + t2)
    TCP_y =      l2*sin(t1) + l3*sin(t1 + t2)
    TCP_z = l4 + d3

URDF skeleton: joint1 (l1, 0, 0) about +z; joint2 (l2, 0, 0) about +z; joint3 prismatic (l3, 0, 0)
along +z; tcp_joint (0, 0, l4). See ``docs/kinematics.md``.
"""

from __future__ import annotations

import numpy as np

from ..shapes import box, rod_x, rod_z
from .base import DemoDefaults, Family, Invariant, PerPoint, TaskDefaults


def _tcp(t1, t2, d3, l1, l2, l3, l4):
    import sympy as sp

    return [l1 + l2 * sp.cos(t1) + l3 * sp.cos(t1 + t2), l2 * sp.sin(t1) + l3 * sp.sin(t1 + t2), l4 + d3]


def _origins(L):
    return {"joint1": (L["l1"], 0.0, 0.0), "joint2": (L["l2"], 0.0, 0.0), "joint3": (L["l3"], 0.0, 0.0),
            "tcp_joint": (0.0, 0.0, L["l4"])}


def _shapes(L, g):
    """A column under the base frame, two horizontal links, a vertical slider rod and a gripper
    box at the TCP."""
    br, bh = float(g["base_radius"]), float(g["base_height"])
    r1, r2, r3 = (float(v) for v in g["link_radius"])
    gx, gy, gz = (float(v) for v in g["gripper_size"])
    l4 = L["l4"]
    rod_lo, rod_hi = (l4 + gz, 0.0) if l4 + gz < 0.0 else (0.0, max(l4, 0.0) + 1e-3)
    return {
        "base_link": rod_z(-bh, 0.0, br),
        "link1": rod_x(0.0, L["l2"], r1),
        "link2": rod_x(0.0, L["l3"], r2),
        "link3": rod_z(rod_lo, rod_hi, r3),
        "tcp": box((gx, gy, gz), (0.0, 0.0, gz / 2.0 if l4 < 0 else -gz / 2.0)),
    }


def _camera(L):
    reach = L["l1"] + L["l2"] + L["l3"]
    return {"target": (0.4 * reach, 0.0, L["l4"] * 0.8), "distance": 2.0 * reach, "yaw": 50.0, "pitch": -28.0}


UP = (0.0, 0.0, 1.0)

FAMILY = Family(
    name="rrp", description="two revolute joints about +z and a linear axis along +z (Makeblock smart servos)",
    param_names=("l1", "l2", "l3", "l4"), signed_params=frozenset({"l4"}),
    joint_types=("revolute", "revolute", "prismatic"), joint_axes=(UP,) * 3,
    expr_fn=_tcp, origins_fn=_origins, shapes_fn=_shapes, camera_fn=_camera, default_scene="default-rrp",
    # eq. 8: l4 = z - d3, then rows [TCP_x, TCP_y, TCP_x(0,0,0)] for l1, l2, l3
    per_point=PerPoint(3, lambda q: np.array([0.0, 0.0, 1.0]), (0, 1, "zero")),
    invariant=Invariant(lambda q, tcp: tcp[:, 2] - q[:, 2], "l4 = z - q3", "z"),
    demo=DemoDefaults(
        deviation={"l2": +0.012, "l3": -0.01},
        # target 4 is 15 mm above the block's top face (z = -0.06): the TCP is lifted over it
        targets=((0.17, 0.05, -0.09), (0.08, 0.12, -0.07), (0.15, -0.06, -0.10), (0.12, 0.09, -0.045)),
        bins=(41, 41, 15),
    ),
    tasks=TaskDefaults(goal=(0.17, 0.05, -0.09), pick=(0.15, -0.06, -0.10), place=(0.08, 0.12, -0.07),
                        tolerance=0.015, held_radius=0.01),
    # the paper's Table 1: the average deviation of lengths derived from simulated operation
    paper_deviation="robot 2: 3.3e-14-3.5e-13 %",
)
