"""The rotational prune of the table fill (numpy only).

For an arm whose joint 1 turns everything but the base about the vertical axis through the
origin, a joint state is ``(q1, p)`` with ``p = (q2, q3)`` a *plane state*: the arm at ``q1`` is
the arm at ``q1 = 0`` turned by ``q1``. Cover the arm at each plane state with balls (centre
``c``, radius ``r``) in cylindrical coordinates ``(rho, alpha, z)``. A ball can touch an
obstacle's axis-aligned box only if

- its height is within ``r`` of the box's height range,
- its distance from the axis is within ``r`` of the box's radial range, and
- turned by ``q1``, its angle ``alpha + q1`` is within ``asin(r / rho)`` of the box's angular
  range (any angle when the box contains the axis or ``rho <= r``).

So for each plane state and box the joint-1 values where contact is possible form one angular
interval per ball; every other ``(q1, p)`` is provably free of that box and needs no PyBullet
check. The test is conservative by construction (a superset of the colliding states).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class CylBox:
    """An axis-aligned box seen from the vertical axis: height, radial and angular ranges."""

    z_lo: float
    z_hi: float
    rho_lo: float
    rho_hi: float
    phi_mid: float
    phi_half: float  # >= pi: every angle

    @classmethod
    def from_aabb(cls, lo, hi) -> "CylBox":
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
        rho_hi = float(np.hypot(corners[:, 0], corners[:, 1]).max())
        dx = max(lo[0], -hi[0], 0.0)
        dy = max(lo[1], -hi[1], 0.0)
        rho_lo = float(np.hypot(dx, dy))
        if rho_lo == 0.0:  # the box contains the axis: every direction
            return cls(float(lo[2]), float(hi[2]), 0.0, rho_hi, 0.0, np.pi)
        mid = np.arctan2((lo[1] + hi[1]) / 2, (lo[0] + hi[0]) / 2)
        dev = wrap(np.arctan2(corners[:, 1], corners[:, 0]) - mid)
        # a convex box not containing the axis subtends less than pi; centre the interval
        a, b = float(dev.min()), float(dev.max())
        return cls(float(lo[2]), float(hi[2]), rho_lo, rho_hi, float(wrap(mid + (a + b) / 2)), (b - a) / 2)


def wrap(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % TWO_PI - np.pi


def to_cylindrical(centers: np.ndarray):
    """(..., 3) points -> (rho, alpha, z), each (...)."""
    return np.hypot(centers[..., 0], centers[..., 1]), np.arctan2(centers[..., 1], centers[..., 0]), centers[..., 2]


def contact_possible(q1: np.ndarray, centers: np.ndarray, radii: np.ndarray, boxes: list[CylBox],
                     margin: float = 1e-3) -> np.ndarray:
    """(P, len(q1)) bool: where the balls of plane state p, turned by q1, may touch a box.

    ``centers`` (P, K, 3) at ``q1 = 0``, ``radii`` (K,) or (P, K). False entries are provably free.
    """
    q1 = np.asarray(q1, dtype=float)
    P = centers.shape[0]
    out = np.zeros((P, len(q1)), dtype=bool)
    if not boxes or P == 0:
        return out
    rho, alpha, z = to_cylindrical(centers)
    r = np.broadcast_to(np.asarray(radii, dtype=float), rho.shape) + margin
    for box in boxes:
        near = (z >= box.z_lo - r) & (z <= box.z_hi + r) & (rho >= box.rho_lo - r) & (rho <= box.rho_hi + r)
        if not near.any():
            continue
        if box.phi_half >= np.pi:
            out |= near.any(axis=1)[:, None]
            continue
        around = near & (rho <= r)  # a ball around the axis reaches every direction
        out |= around.any(axis=1)[:, None]
        ps, ks = np.nonzero(near & ~around)
        if len(ps) == 0:
            continue
        widen = np.arcsin(np.clip(r[ps, ks] / rho[ps, ks], 0.0, 1.0))
        half = box.phi_half + widen + 1e-9
        # contact possible where |wrap(q1 + alpha - phi_mid)| <= half, per (ball, q1)
        dev = np.abs(wrap(q1[None, :] + (alpha[ps, ks] - box.phi_mid)[:, None]))
        hit = dev <= half[:, None]
        np.logical_or.at(out, ps, hit)
    return out
