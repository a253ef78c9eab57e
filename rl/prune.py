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
check. The test is conservative by construction (a superset of the colliding states). A sphere
or an upright cylinder (:class:`Ring`) gives the interval exactly by the law of cosines. The
axis may be any vertical line (the caller measures positions from it): :func:`near_bins` turns
each ball's interval into a range of joint-1 bins.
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


@dataclass(frozen=True)
class Ring:
    """A sphere or a vertical cylinder seen from the vertical axis: its axis at distance
    ``rho`` and angle ``phi``, its ``radius``, and its height: ``z_lo..z_hi`` (a cylinder) or
    ``z_lo == z_hi`` the centre (a sphere). A ball's angles of possible contact follow exactly
    from the law of cosines (tighter than a box's angular range)."""

    rho: float
    phi: float
    radius: float
    z_lo: float
    z_hi: float
    sphere: bool

    def reach(self, z, r):
        """The largest horizontal distance between a ball's centre (height ``z``, radius ``r``)
        and the axis at which they may touch; NaN where they cannot at any."""
        if self.sphere:
            h2 = (self.radius + r) ** 2 - (z - self.z_lo) ** 2
            return np.where(h2 >= 0.0, np.sqrt(np.maximum(h2, 0.0)), np.nan)
        vz = np.maximum(np.maximum(self.z_lo - z, z - self.z_hi), 0.0)
        return np.where(vz <= r, self.radius + np.sqrt(np.maximum(r * r - vz * vz, 0.0)), np.nan)


def wrap(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % TWO_PI - np.pi


def to_cylindrical(centers: np.ndarray):
    """(..., 3) points -> (rho, alpha, z), each (...)."""
    return np.hypot(centers[..., 0], centers[..., 1]), np.arctan2(centers[..., 1], centers[..., 0]), centers[..., 2]


def near_bins(q1_first: float, q1_step: float, b1: int, centers: np.ndarray, radii: np.ndarray,
              owner: np.ndarray, n_owners: int, box: CylBox | Ring, margin: float, cylindrical=None) -> np.ndarray:
    """(n_owners, b1, P) bool: where a ball of ``owner`` k (a solid), at plane state p turned by
    ``q1_first + i * q1_step`` (i < b1), may come within ``margin`` of the box. False entries
    are provably farther. ``centers`` (P, K, 3) at ``q1 = 0``, ``radii`` and ``owner`` (K,).

    Each ball's contact interval becomes a range of joint-1 bins (a difference array summed
    along the bins), so the cost is O(K P + n_owners b1 P) cheap operations, not a test per
    (ball, state). ``cylindrical``: :func:`to_cylindrical` of ``centers``, if the caller has it."""
    P, K = centers.shape[:2]
    diff = np.zeros((n_owners, b1 + 1, P), dtype=np.int16)
    if P == 0 or K == 0:
        return diff[:, :b1] > 0
    rho, alpha, z = to_cylindrical(centers) if cylindrical is None else cylindrical
    span = q1_step * (b1 - 1)
    for k in range(K):
        r = float(radii[k]) + margin
        d = diff[owner[k]]
        if isinstance(box, Ring):
            h = box.reach(z[:, k], r)
            reach = ~np.isnan(h)
            h = np.where(reach, h, 0.0) + 1e-9
            rk = rho[:, k]
            prod = 2.0 * rk * box.rho
            on_axis = prod <= 0.0                      # the horizontal distance cannot change
            c = (rk * rk + box.rho * box.rho - h * h) / np.where(on_axis, 1.0, prod)
            near = reach & np.where(on_axis, np.abs(rk - box.rho) <= h, c <= 1.0)
            full = near & (on_axis | (c <= -1.0))
            part = np.flatnonzero(near & ~full)
            half = np.arccos(np.clip(c[part], -1.0, 1.0)) + 1e-9   # |wrap(q1 - mid)| <= half
            mid = box.phi - alpha[part, k]
        else:
            near = (z[:, k] >= box.z_lo - r) & (z[:, k] <= box.z_hi + r) & \
                   (rho[:, k] >= box.rho_lo - r) & (rho[:, k] <= box.rho_hi + r)
            full = near & ((rho[:, k] <= r) | (box.phi_half >= np.pi))   # every direction
            part = np.flatnonzero(near & ~full)
            half = box.phi_half + np.arcsin(np.clip(r / rho[part, k], 0.0, 1.0)) + 1e-9
            mid = box.phi_mid - alpha[part, k]                 # contact where |wrap(q1 - mid)| <= half
        if not near.any():
            continue
        d[0, full] += 1
        d[b1, full] -= 1
        if len(part) == 0:
            continue
        k_lo = int(np.floor((q1_first - (mid + half).max()) / TWO_PI))
        k_hi = int(np.ceil((q1_first + span - (mid - half).min()) / TWO_PI))
        for n in range(k_lo, k_hi + 1):
            i_lo = np.maximum(np.ceil((mid - half + n * TWO_PI - q1_first) / q1_step - 1e-6), 0).astype(np.int64)
            i_hi = np.minimum(np.floor((mid + half + n * TWO_PI - q1_first) / q1_step + 1e-6), b1 - 1).astype(np.int64)
            ok = i_lo <= i_hi
            d[i_lo[ok], part[ok]] += 1         # one interval per state and image: no repeats
            d[i_hi[ok] + 1, part[ok]] -= 1
    np.cumsum(diff, axis=1, out=diff)
    return diff[:, :b1] > 0
