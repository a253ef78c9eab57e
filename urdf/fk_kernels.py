"""Numpy kernels of the model's forward kinematics, batched over joint states.

Rotations are held "structure of arrays": ``R`` of shape (3, 3, *batch), so every entry
``R[i, j]`` is one contiguous array over the batch and a 3 x 3 product is 27 vector
multiply-adds (numpy's stacked ``matmul`` of small matrices is several times slower). Products
with a constant matrix skip its zero entries (URDF axes and origins are mostly axis-aligned).
``None`` stands for the identity rotation and the zero translation of the base frame.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["aos_points", "aos_rotations", "mat_const", "mat_mat", "mat_vec_const", "rotation_entries"]

def _sum(terms: Sequence[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    if not terms:
        return np.zeros(shape)
    out = terms[0].copy() if isinstance(terms[0], np.ndarray) else np.full(shape, terms[0])
    for t in terms[1:]:
        out += t
    return out


def mat_const(R: np.ndarray | None, C: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``R @ C`` for a batch of rotations ``R`` (3, 3, *shape) (None: identity) and a constant C (3, 3)."""
    out = np.empty((3, 3) + shape)
    if R is None:
        out[...] = C.reshape((3, 3) + (1,) * len(shape))
        return out
    for i in range(3):
        for k in range(3):
            out[i, k] = _sum([R[i, j] * C[j, k] for j in range(3) if C[j, k] != 0.0], shape)
    return out


def mat_vec_const(R: np.ndarray | None, v: np.ndarray, p: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """``p + R @ v`` (3, *shape) for rotations ``R`` (None: identity), a constant ``v`` (3,) and
    points ``p`` (3, *shape) (None: zero)."""
    out = np.empty((3,) + shape)
    for i in range(3):
        if R is None:
            terms: list[np.ndarray] = [np.full(shape, float(v[i]))] if v[i] != 0.0 else []
        else:
            terms = [R[i, j] * v[j] for j in range(3) if v[j] != 0.0]
        if p is not None:
            terms.append(p[i])
        out[i] = _sum(terms, shape)
    return out


def mat_mat(R: np.ndarray | None, M: np.ndarray) -> np.ndarray:
    """``R @ M`` for two batches of rotations (3, 3, *shape) (``R`` None: identity)."""
    if R is None:
        return M
    out = np.empty(M.shape)
    for i in range(3):
        for k in range(3):
            out[i, k] = R[i, 0] * M[0, k] + R[i, 1] * M[1, k] + R[i, 2] * M[2, k]
    return out


def rotation_entries(A: np.ndarray, AK: np.ndarray, AK2: np.ndarray, s: np.ndarray, c1: np.ndarray) -> np.ndarray:
    """``A + s AK + c1 AK2`` (3, 3, *shape): a revolute joint's fixed rotation times its motion
    (Rodrigues, ``s = sin t``, ``c1 = 1 - cos t``)."""
    shape = s.shape
    out = np.empty((3, 3) + shape)
    for i in range(3):
        for j in range(3):
            terms: list[np.ndarray] = []
            if AK[i, j] != 0.0:
                terms.append(s * AK[i, j])
            if AK2[i, j] != 0.0:
                terms.append(c1 * AK2[i, j])
            if terms:
                e = _sum(terms, shape)
                if A[i, j] != 0.0:
                    e += A[i, j]
                out[i, j] = e
            else:
                out[i, j] = A[i, j]
    return out


def aos_rotations(R: np.ndarray) -> np.ndarray:
    """(3, 3, *shape) -> (*shape, 3, 3)."""
    return np.moveaxis(R, (0, 1), (-2, -1))


def aos_points(p: np.ndarray) -> np.ndarray:
    """(3, *shape) -> (*shape, 3)."""
    return np.moveaxis(p, 0, -1)
