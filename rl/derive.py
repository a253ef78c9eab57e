"""What a table derives instead of storing (numpy only): next states from the grid, the 2n
motion verdicts from the collision verdicts and the motion proof, TCPs from the URDF's chain,
and the bit packing of boolean arrays on disk (n: the grid's joints).

- ``next_states(grid)``: the grid's moves, (S, 2n) int32 (equal to ``Grid.next_states``);
- ``motion_verdicts(grid, collides, motion_up)``: (S, 2n) bool, a move collides when either end
  state collides or its clearance proof failed (``motion_up[s, j]``: the move from ``s`` one bin
  up along joint ``j``; the move back down shares it); a stay never collides;
- ``grid_tcp(ps, grid)``: (S, 3) float32, the TCP of every grid state by the kinematic chain the
  URDF is written from: for a family, its joint origins, axes and types (translations, then a
  rotation about or a slide along the axis) evaluated joint by joint over the grid's axes; for a
  URDF robot its model's FK (:class:`armtwin.urdf.RobotModel`) in chunks of states.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

from .grid import Grid

if TYPE_CHECKING:
    from armtwin.urdf import Robot

#: states per chunk of a URDF robot's grid TCPs
TCP_CHUNK = 262_144


def axis_values(grid: Grid, j: int) -> np.ndarray:
    """Joint j's grid values, computed exactly as :meth:`Grid.q` does (a slab's as its grid's)."""
    return grid.axis_values(j)


def states_q(grid: Grid) -> np.ndarray:
    """(S, n) the joint values of every grid state, equal to ``grid.q(np.arange(S))`` (built from
    the axes by broadcasting, without decoding S indices)."""
    n = grid.n_joints
    out = np.empty(grid.shape + (n,))
    for j in range(n):
        shape = [1] * n
        shape[j] = grid.shape[j]
        out[..., j] = axis_values(grid, j).reshape(shape)
    return out.reshape(grid.n_states, n)


def has_up(grid: Grid, j: int) -> np.ndarray:
    """(S,) bool: the state has a neighbour one bin up along joint j."""
    shape = [1] * grid.n_joints
    shape[j] = grid.shape[j]
    return np.broadcast_to((np.arange(grid.shape[j]) < grid.shape[j] - 1).reshape(shape), grid.shape).ravel()


def next_states(grid: Grid) -> np.ndarray:
    n = grid.n_joints
    s = np.arange(grid.n_states, dtype=np.int32).reshape(grid.shape)
    out = np.empty(grid.shape + (grid.n_actions,), dtype=np.int32)
    for j in range(n):
        stride = int(np.prod(grid.bins[j + 1:]))
        down, up = out[..., 2 * j], out[..., 2 * j + 1]
        down[...] = s
        up[...] = s
        lo, hi = [slice(None)] * n, [slice(None)] * n
        lo[j], hi[j] = slice(0, -1), slice(1, None)
        up[tuple(lo)] += stride
        down[tuple(hi)] -= stride
    return out.reshape(grid.n_states, grid.n_actions)


def motion_verdicts(grid: Grid, collides: np.ndarray, motion_up: np.ndarray) -> np.ndarray:
    n = grid.n_joints
    c = np.asarray(collides, dtype=bool).reshape(grid.shape)
    up = np.asarray(motion_up, dtype=bool).reshape(grid.shape + (n,))
    out = np.zeros(grid.shape + (grid.n_actions,), dtype=bool)
    for j in range(n):
        lo, hi = [slice(None)] * n, [slice(None)] * n
        lo[j], hi[j] = slice(0, -1), slice(1, None)
        lo, hi = tuple(lo), tuple(hi)
        bad = up[lo + (j,)] | c[lo] | c[hi]
        out[lo + (2 * j + 1,)] = bad
        out[hi + (2 * j,)] = bad
    return out.reshape(grid.n_states, grid.n_actions)


def _rotation(axis, theta) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _chain(ps):
    fam = ps.family
    origins = fam.joint_origins(ps.lengths)
    if "tcp_joint" not in origins or any(n not in origins for n in fam.joint_names):
        raise ArmtwinError(f"family {fam.name}: joint origins must name {', '.join(fam.joint_names)} and tcp_joint")
    return fam, origins


def chain_tcp(ps: "Robot", Q: ArrayLike) -> np.ndarray:
    """(N, 3) float64: the chain's TCP at joint states Q (N, n)."""
    if getattr(ps, "family", None) is None:
        return ps.model().tcp(np.asarray(Q, dtype=float).reshape(-1, ps.nq))
    fam, origins = _chain(ps)
    Q = np.asarray(Q, dtype=float).reshape(-1, fam.n_joints)
    v = np.broadcast_to(np.asarray(origins["tcp_joint"], dtype=float), (len(Q), 3)).copy()
    for j in reversed(range(fam.n_joints)):
        a = np.asarray(fam.joint_axes[j], dtype=float)
        if fam.joint_types[j] == "prismatic":
            v = v + Q[:, j:j + 1] * (a / np.linalg.norm(a))
        else:
            v = np.einsum("nij,nj->ni", _rotation(a, Q[:, j]), v)
        v = np.asarray(origins[fam.joint_names[j]], dtype=float) + v
    return v


def grid_tcp(ps: "Robot", grid: Grid) -> np.ndarray:
    """(S, 3) float32: the chain's TCP at every grid state, joint by joint over the axes (plain
    products and sums, so every machine gets the same numbers); a URDF robot's by its model."""
    if getattr(ps, "family", None) is None:
        model = ps.model()
        out = np.empty((grid.n_states, 3), dtype=np.float32)
        for a in range(0, grid.n_states, TCP_CHUNK):
            s = np.arange(a, min(a + TCP_CHUNK, grid.n_states))
            out[a:a + len(s)] = model.tcp(grid.q(s))
        return out
    fam, origins = _chain(ps)
    v = np.asarray(origins["tcp_joint"], dtype=float)[None, :]     # points (M, 3) in joint j's frame
    for j in reversed(range(fam.n_joints)):
        q = axis_values(grid, j)
        o = np.asarray(origins[fam.joint_names[j]], dtype=float)
        out = np.empty((len(q), len(v), 3), dtype=np.float32 if j == 0 else np.float64)
        if fam.joint_types[j] == "prismatic":
            a = np.asarray(fam.joint_axes[j], dtype=float)
            a = a / np.linalg.norm(a)
            for k in range(3):  # xyz
                out[:, :, k] = (o[k] + v[None, :, k]) + q[:, None] * a[k]
        else:
            R = _rotation(fam.joint_axes[j], q)
            for k in range(3):  # xyz
                out[:, :, k] = o[k] + (R[:, k, 0, None] * v[None, :, 0] + R[:, k, 1, None] * v[None, :, 1]
                                       + R[:, k, 2, None] * v[None, :, 2])
        v = out.reshape(-1, 3)
    return v


def pack(bits: np.ndarray) -> np.ndarray:
    """A boolean array as packed bytes (uint8, little bit order)."""
    return np.packbits(np.asarray(bits, dtype=bool).ravel(), bitorder="little")


def unpack(data: np.ndarray, shape: tuple[int, ...], what: str) -> np.ndarray:
    """Packed bytes back to a boolean array of ``shape``; ArmtwinError on a wrong length/dtype."""
    n = int(np.prod(shape))
    if not isinstance(data, np.ndarray) or data.dtype != np.uint8 or data.shape != ((n + 7) // 8,):
        got = f"{data.dtype} {data.shape}" if isinstance(data, np.ndarray) else type(data).__name__
        raise ArmtwinError(f"{what} must be {(n + 7) // 8} packed bytes (uint8); got {got}")
    return np.unpackbits(data, count=n, bitorder="little").view(bool).reshape(shape)
