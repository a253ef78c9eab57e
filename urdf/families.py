"""Robot families: parameter names, joint layout and the symbolic forward kinematics.

The kinematics follow ``SPEC.md`` (the paper's printed equations contain errors):

``rrr`` (HEBI X-series, three revolute joints; parameters l1, l2, l3, o1)::

    r     = l2*cos(t2) + l3*cos(t2 + t3)
    TCP_x = r*cos(t1) + o1*sin(t1)
    TCP_y = r*sin(t1) - o1*cos(t1)
    TCP_z = l1 + l2*sin(t2) + l3*sin(t2 + t3)

``rrp`` (Makeblock smart servos, two revolute joints and a linear axis; l1, l2, l3, l4)::

    TCP_x = l1 + l2*cos(t1) + l3*cos(t1 + t2)
    TCP_y =      l2*sin(t1) + l3*sin(t1 + t2)
    TCP_z = l4 + d3
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import sympy as sp

from .errors import ArmtwinError

JOINT_NAMES = ("joint1", "joint2", "joint3")
LINK_NAMES = ("base_link", "link1", "link2", "link3", "tcp")


@dataclass(frozen=True)
class Family:
    """A kinematic family: what its parameters are and how they place the TCP.

    ``tcp_expr`` is the base2tcp position as a sympy column vector in ``q_symbols`` and
    ``p_symbols``; ``fk`` is its vectorised numpy form.
    """

    name: str
    description: str
    param_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    joint_axes: tuple[tuple[float, float, float], ...]
    q_symbols: tuple[sp.Symbol, ...]
    p_symbols: tuple[sp.Symbol, ...]
    tcp_expr: sp.Matrix
    #: parameters that may be zero or negative (offsets); all others must be > 0
    signed_params: frozenset[str] = frozenset()
    joint_names: tuple[str, ...] = JOINT_NAMES
    _fk: Callable = field(default=None, repr=False, compare=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_types)

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    def joint_unit(self, j: int) -> str:
        """'rad' for a revolute joint, 'm' for a prismatic one."""
        return "m" if self.joint_types[j] == "prismatic" else "rad"

    def fk(self, q, p) -> np.ndarray:
        """base2tcp position for joint states ``q`` (..., 3) and lengths ``p`` (4,) or (..., 4)."""
        q = np.asarray(q, dtype=float)
        p = np.asarray(p, dtype=float)
        if q.shape[-1:] != (self.n_joints,):
            raise ArmtwinError(
                f"{self.name}: expected joint states with {self.n_joints} values; got shape {q.shape}"
            )
        if p.shape[-1:] != (self.n_params,):
            raise ArmtwinError(
                f"{self.name}: expected {self.n_params} parameters {self.param_names}; got shape {p.shape}"
            )
        shape = np.broadcast_shapes(q.shape[:-1], p.shape[:-1])
        qb = np.broadcast_to(q, shape + (self.n_joints,))
        pb = np.broadcast_to(p, shape + (self.n_params,))
        cols = self._fk(*np.moveaxis(qb, -1, 0), *np.moveaxis(pb, -1, 0))
        return np.stack([np.broadcast_to(np.asarray(c, dtype=float), shape) for c in cols], axis=-1)


def _make(name, description, param_names, joint_types, joint_axes, expr_fn, signed) -> Family:
    q = sp.symbols("q1 q2 q3", real=True)
    p = sp.symbols(" ".join(param_names), real=True)
    expr = sp.Matrix(expr_fn(*q, *p))
    fk = sp.lambdify((*q, *p), list(expr), modules="numpy", cse=True)
    return Family(
        name=name,
        description=description,
        param_names=tuple(param_names),
        joint_types=tuple(joint_types),
        joint_axes=tuple(joint_axes),
        q_symbols=tuple(q),
        p_symbols=tuple(p),
        tcp_expr=expr,
        signed_params=frozenset(signed),
        _fk=fk,
    )


def _rrr_tcp(t1, t2, t3, l1, l2, l3, o1):
    r = l2 * sp.cos(t2) + l3 * sp.cos(t2 + t3)
    return [
        r * sp.cos(t1) + o1 * sp.sin(t1),
        r * sp.sin(t1) - o1 * sp.cos(t1),
        l1 + l2 * sp.sin(t2) + l3 * sp.sin(t2 + t3),
    ]


def _rrp_tcp(t1, t2, d3, l1, l2, l3, l4):
    return [
        l1 + l2 * sp.cos(t1) + l3 * sp.cos(t1 + t2),
        l2 * sp.sin(t1) + l3 * sp.sin(t1 + t2),
        l4 + d3,
    ]


FAMILIES: dict[str, Family] = {
    "rrr": _make(
        "rrr",
        "three revolute joints (HEBI X-series): yaw, then two parallel pitch joints",
        ("l1", "l2", "l3", "o1"),
        ("revolute", "revolute", "revolute"),
        ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (0.0, -1.0, 0.0)),
        _rrr_tcp,
        {"o1"},
    ),
    "rrp": _make(
        "rrp",
        "two revolute joints about +z and a linear axis along +z (Makeblock smart servos)",
        ("l1", "l2", "l3", "l4"),
        ("revolute", "revolute", "prismatic"),
        ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0)),
        _rrp_tcp,
        {"l4"},
    ),
}


def get_family(name: str) -> Family:
    try:
        return FAMILIES[name]
    except KeyError:
        raise ArmtwinError(
            f"unknown robot family {name!r}; expected one of {', '.join(sorted(FAMILIES))}"
        ) from None
