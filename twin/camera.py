"""Fitting a render camera to what must be in the picture (numpy only; PyBullet's yaw-pitch
camera convention, twin.render's field of view).

:func:`fit_camera` places a fixed three-quarter view so that every given point is inside a
picture of a given size; :func:`box_corners` turns axis-aligned boxes (a twin's link bounds)
into the points to fit.
"""

from __future__ import annotations

from typing import Any

import math

import numpy as np
from numpy.typing import ArrayLike

#: degrees: twin.render's vertical field of view
FOV_DEG = 45.0
#: the three-quarter view's yaw and pitch (degrees), as the families' default cameras
VIEW = {"yaw": 50.0, "pitch": -28.0}


def box_corners(bounds: ArrayLike) -> np.ndarray:
    """The 8 corners (N * 8, 3) of every axis-aligned box in ``bounds`` (N, 2, 3): (min, max)."""
    b = np.asarray(bounds, dtype=float).reshape(-1, 2, 3)
    pick = np.array([[i >> k & 1 for k in range(3)] for i in range(8)])            # (8, 3) of 0/1
    return np.where(pick[None] == 0, b[:, None, 0, :], b[:, None, 1, :]).reshape(-1, 3)


def fit_camera(points: Any, width: int, height: int, yaw: float = VIEW["yaw"], pitch: float = VIEW["pitch"],
               margin: float = 0.1) -> dict:
    """A camera dict (target, distance, yaw, pitch; PyBullet's yaw-pitch convention) whose view
    holds every point of ``points`` (N, 3), with ``margin`` (a fraction of the distance) around
    them, in a ``width`` x ``height`` picture with twin.render's vertical field of view."""
    cy, sy = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    cp, sp = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
    rot = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]]) @ \
        np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    fwd, up = rot @ np.array([0.0, 1.0, 0.0]), rot @ np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up)
    tan_v = math.tan(math.radians(FOV_DEG / 2)) / (1.0 + margin)
    tan_h = tan_v * width / height
    pts = np.asarray(points, dtype=np.float64)
    target = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    for _ in range(4):      # distance that holds every point, then centre the picture on them
        rel = pts - target
        x, y, z = rel @ right, rel @ up, rel @ fwd
        dist = float(max(np.max(np.abs(x) / tan_h - z), np.max(np.abs(y) / tan_v - z), 1e-3))
        depth = dist + z
        u, v = x / depth, y / depth
        target = target + dist * (0.5 * (u.max() + u.min()) * right + 0.5 * (v.max() + v.min()) * up)
    rel = pts - target
    dist = float(max(np.max(np.abs(rel @ right) / tan_h - rel @ fwd), np.max(np.abs(rel @ up) / tan_v - rel @ fwd)))
    return {"target": tuple(float(c) for c in target), "distance": dist, "yaw": float(yaw), "pitch": float(pitch)}
