"""Homogeneous transforms the URDF way: ``xyz`` then ``rpy`` (R = Rz(yaw) Ry(pitch) Rx(roll)).

Pure numpy, shared by the robot model, the URDF loader and the calibration's URDF rewrite.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["axis_rotation", "rpy_from_matrix", "rpy_matrix", "transform"]


def rpy_matrix(rpy: "Sequence[float] | np.ndarray") -> np.ndarray:
    """The rotation (3, 3) of URDF roll, pitch, yaw (fixed axes x, y, z)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def transform(xyz: "Sequence[float] | np.ndarray" = (0.0, 0.0, 0.0),
              rpy: "Sequence[float] | np.ndarray" = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The 4 x 4 transform of a URDF ``<origin xyz rpy>``."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = np.asarray(xyz, dtype=float)
    return T


def rpy_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw of a rotation matrix (the inverse of :func:`rpy_matrix`; at pitch
    +-pi/2 the roll takes the whole remaining rotation and yaw is 0)."""
    R = np.asarray(R, dtype=float)
    sp = -float(R[2, 0])
    if abs(sp) >= 1.0 - 1e-12:
        pitch = math.copysign(math.pi / 2, sp)
        roll = math.atan2(-float(R[1, 2]), float(R[1, 1]))
        return roll, pitch, 0.0
    pitch = math.asin(max(-1.0, min(1.0, sp)))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw


def axis_rotation(axis: "Sequence[float] | np.ndarray", angle: float) -> np.ndarray:
    """The rotation (3, 3) by ``angle`` (rad) about the unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)
