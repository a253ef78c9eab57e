"""The implicit joint grid of the lattice search, for any number of joints (numpy only).

A :class:`Lattice` is :class:`armtwin.rl.Grid` without its three-joint tables: ``bins[j]``
values per joint from ``lower[j]`` to ``upper[j]`` (both included), the same joint values and the
same flat state indices (C order, as ``np.ravel_multi_index``), neighbours by index arithmetic,
nothing enumerated.
"""

from __future__ import annotations

import itertools
import math
from typing import Sequence

import numpy as np

from armtwin.errors import ArmtwinError

__all__ = ["Lattice"]


class Lattice:
    """A regular joint grid of any dimension: ``bins[j]`` values per joint from ``lower[j]`` to
    ``upper[j]`` (both included). Joint values equal :class:`armtwin.rl.Grid`'s for the same
    limits and bins, and so do flat state indices (C order)."""

    def __init__(self, lower, upper, bins) -> None:
        lower = np.asarray(lower, dtype=np.float64).reshape(-1)
        upper = np.asarray(upper, dtype=np.float64).reshape(-1)
        n = lower.size
        if n < 1 or upper.size != n:
            raise ArmtwinError(f"lattice limits must have the same number (>= 1) of values per side; "
                               f"got {lower.size} and {upper.size}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ArmtwinError("lattice limits must be finite numbers")
        bad = np.flatnonzero(~(lower < upper))
        if bad.size:
            j = int(bad[0])
            raise ArmtwinError(f"lattice lower limit must be below the upper one; got {lower[j]} >= {upper[j]} "
                               f"for joint {j + 1}")
        raw = np.asarray(bins)
        if raw.dtype.kind not in "iuf":
            raise ArmtwinError(f"bins is {bins!r}; expected one whole number >= 2 or {n} of them")
        b = np.broadcast_to(raw, (n,)) if raw.ndim == 0 else raw.reshape(-1)
        if b.shape != (n,):
            raise ArmtwinError(f"bins must be one int or {n} ints; got {list(np.ravel(raw))}")
        if not np.all(np.mod(b, 1) == 0) or np.any(b < 2):
            raise ArmtwinError(f"bins must be whole numbers >= 2 per joint; got {list(np.ravel(b))}")
        self.n = int(n)
        self.lower = lower
        self.upper = upper
        self.bins = b.astype(np.int64)
        self.shape = tuple(int(v) for v in self.bins)
        self.step_size = (upper - lower) / (self.bins - 1)
        self.n_states = math.prod(self.shape)
        self.strides = tuple(math.prod(self.shape[j + 1:]) for j in range(self.n))

    @classmethod
    def of(cls, grid) -> "Lattice":
        """The lattice of a grid (anything with ``lower``, ``upper`` and ``bins``, e.g. a Grid)."""
        return cls(grid.lower, grid.upper, grid.bins)

    def encode(self, idx: Sequence[int]) -> int:
        """Per-joint bin indices -> flat state."""
        if len(idx) != self.n or any(not 0 <= int(i) < b for i, b in zip(idx, self.shape)):
            raise ArmtwinError(f"bin index {list(idx)} outside the lattice; expected {self.n} indices "
                               f"0 <= idx < {self.shape}")
        return sum(int(i) * s for i, s in zip(idx, self.strides))

    def decode(self, s: int) -> tuple[int, ...]:
        """Flat state -> per-joint bin indices."""
        s = int(s)
        if not 0 <= s < self.n_states:
            raise ArmtwinError(f"state {s} outside the lattice; expected 0 <= s < {self.n_states}")
        out = []
        for st in self.strides:
            i, s = divmod(s, st)
            out.append(i)
        return tuple(out)

    def q(self, s: int) -> np.ndarray:
        """Joint values (n,) of flat state ``s`` (never beyond ``upper``)."""
        return self.q_of_index(self.decode(s))

    def q_of_index(self, idx) -> np.ndarray:
        """Joint values (..., n) of bin indices (..., n)."""
        return np.minimum(self.lower + np.asarray(idx, dtype=np.float64) * self.step_size, self.upper)

    def nearest(self, q) -> int:
        """The flat state nearest (per joint) to joint values ``q`` (clipped to the lattice)."""
        q = self.check_q(q, "joint state")
        idx = np.clip(np.rint((q - self.lower) / self.step_size), 0, self.bins - 1).astype(np.int64)
        return self.encode(tuple(int(i) for i in idx))

    def corners(self, q) -> list[int]:
        """The flat states less than one bin from ``q`` in every joint (its cell's corners: one state
        if ``q`` is a grid point, at most ``2**n``), ascending."""
        q = self.check_q(q, "joint state")
        t = (q - self.lower) / self.step_size
        per = []
        for j in range(self.n):
            lo, hi = max(0, math.floor(t[j]) - 1), min(self.shape[j] - 1, math.ceil(t[j]) + 1)
            cand = [b for b in range(lo, hi + 1)
                    if abs(min(self.lower[j] + b * self.step_size[j], self.upper[j]) - q[j])
                    < self.step_size[j] * (1.0 - 1e-9)]
            per.append(cand)
        return sorted(self.encode(c) for c in itertools.product(*per))

    def check_q(self, q, what: str = "joint state") -> np.ndarray:
        """``q`` as (n,) floats, or ArmtwinError: not n finite values within the lattice's range."""
        arr = np.asarray(q, dtype=np.float64)
        if arr.shape != (self.n,):
            raise ArmtwinError(f"{what} must have {self.n} values; got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ArmtwinError(f"{what} must be finite; got {arr.tolist()}")
        if np.any(arr < self.lower - 1e-9) or np.any(arr > self.upper + 1e-9):
            j = int(np.flatnonzero((arr < self.lower - 1e-9) | (arr > self.upper + 1e-9))[0])
            raise ArmtwinError(f"{what}: joint {j + 1} = {arr[j]:.6g} is outside the lattice's range "
                               f"[{self.lower[j]:.6g}, {self.upper[j]:.6g}]")
        return arr

    def key(self) -> dict:
        """A JSON-able description (for hashes and files)."""
        return {"lower": [float(v) for v in self.lower], "upper": [float(v) for v in self.upper],
                "bins": [int(b) for b in self.bins]}

    def __repr__(self) -> str:
        return f"Lattice(lower={self.lower.tolist()}, upper={self.upper.tolist()}, bins={self.shape})"
