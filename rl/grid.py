"""Joint grids: the discrete state space of the planners.

A :class:`Grid` spans a box in joint space (``lower`` .. ``upper`` per joint, both ends
included) with ``bins`` points per joint, for any number of joints ``n`` (the robot's ``nq``).
A state is the flat index of a grid point, ``np.ravel_multi_index(idx, shape)`` (C order: joint
1 varies slowest).

Actions move one joint one bin: action ``a = 2*j + k`` moves joint ``j`` (0..n-1) by ``-1``
bin for ``k = 0`` and ``+1`` bin for ``k = 1``, so there are ``2 n`` actions. A move that
would leave the grid leaves the state unchanged (the neutral "stay").
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

if TYPE_CHECKING:
    from armtwin.urdf import Robot


def action_of(joint: int, direction: int, n_joints: int | None = None) -> int:
    """Action index that moves ``joint`` (0-based) by ``direction`` (-1 or +1) bins (checked
    against ``n_joints`` when given)."""
    if direction not in (-1, 1) or joint < 0 or (n_joints is not None and joint >= n_joints):
        top = "" if n_joints is None else f"..{n_joints - 1}"
        raise ArmtwinError(f"no action for joint {joint} direction {direction}; "
                           f"expected joint 0{top} and direction -1 or +1")
    return 2 * joint + (1 if direction > 0 else 0)


class Grid:
    """A regular grid over the robot's joints (see the module docstring).

    ``Grid(lower, upper, bins)`` with ``lower``/``upper`` of shape (n,) and ``bins`` an int or
    n ints, each >= 2.
    """

    def __init__(self, lower: ArrayLike, upper: ArrayLike, bins: Any):
        lower = np.asarray(lower, dtype=np.float64).reshape(-1)
        upper = np.asarray(upper, dtype=np.float64).reshape(-1)
        n_joints = lower.size
        if n_joints == 0 or upper.shape != lower.shape:
            raise ArmtwinError(f"grid limits must have one value per joint on each side; "
                               f"got {lower.size} and {upper.size}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ArmtwinError("grid limits must be finite numbers")
        bins_arr = np.broadcast_to(np.asarray(bins), (n_joints,)) if np.ndim(bins) == 0 \
            else np.asarray(bins)
        if bins_arr.shape != (n_joints,):
            raise ArmtwinError(f"bins must be one int or {n_joints} ints (one per joint); got {list(np.ravel(bins))}")
        if bins_arr.dtype.kind not in "iuf":        # a bool, a string, None: not a count
            raise ArmtwinError(f"bins is {bins!r}; expected one whole number >= 2 or {n_joints} of them")
        if not np.all(np.equal(np.mod(bins_arr, 1), 0)):
            raise ArmtwinError(f"bins must be whole numbers; got {list(bins_arr)}")
        bins_arr = bins_arr.astype(np.int64)
        for j, b in enumerate(bins_arr):
            if b < 2:
                raise ArmtwinError(f"bins must be >= 2 per joint; got {int(b)} for joint {j + 1}")
        for j in range(n_joints):
            if not lower[j] < upper[j]:
                raise ArmtwinError(f"grid lower limit must be below the upper one; got "
                                   f"{lower[j]} >= {upper[j]} for joint {j + 1}")
        n = int(np.prod(bins_arr.astype(object)))     # exact: no int64 overflow for many joints
        if n > 2**31 - 1:
            raise ArmtwinError(f"grid too large: {n} states; expected fewer than 2**31")
        self.lower = lower
        self.upper = upper
        #: the number of joints (the grid's dimension) and of actions (two per joint)
        self.n_joints = n_joints
        self.n_actions = 2 * n_joints
        self.bins = bins_arr
        self.shape = tuple(int(b) for b in bins_arr)
        self.n_states = n
        self.step_size = (upper - lower) / (bins_arr - 1)
        # a slab of a larger grid computes its joint values as that grid does (see slab())
        self.origin = np.zeros(n_joints, dtype=np.int64)
        self.parent_key: dict | None = None
        self._base = (lower, upper)
        self._whole: Grid | None = None

    @classmethod
    def for_robot(cls, ps: "Robot", bins: Any) -> "Grid":
        """The grid covering a robot's joint limits (``ps.lower`` .. ``ps.upper``)."""
        return cls(ps.lower, ps.upper, bins)

    # -- index conversions ---------------------------------------------------------------
    def encode(self, idx: ArrayLike) -> np.ndarray:
        """Per-joint bin indices ``(..., n)`` -> flat states ``(...)`` (int64)."""
        idx = np.asarray(idx)
        if idx.shape[-1:] != (self.n_joints,):
            raise ArmtwinError(f"bin indices must end in a dimension of {self.n_joints}; got shape {idx.shape}")
        if np.any(idx < 0) or np.any(idx >= self.bins):
            raise ArmtwinError(f"bin index outside the grid; expected 0 <= idx < {self.shape}")
        return np.asarray(np.ravel_multi_index(tuple(np.moveaxis(idx, -1, 0)), self.shape), dtype=np.int64)

    def decode(self, s: ArrayLike) -> np.ndarray:
        """Flat states ``(...)`` -> per-joint bin indices ``(..., n)`` (int64)."""
        s = np.asarray(s)
        if np.any(s < 0) or np.any(s >= self.n_states):
            raise ArmtwinError(f"state outside the grid; expected 0 <= s < {self.n_states}")
        return np.stack(np.unravel_index(s, self.shape), axis=-1).astype(np.int64)

    def q(self, s: ArrayLike) -> np.ndarray:
        """Joint values ``(..., n)`` of flat states ``(...)`` (never outside lower..upper)."""
        base, top = self._base
        return np.minimum(base + (self.decode(s) + self.origin) * self.step_size, top)

    def axis_values(self, j: int) -> np.ndarray:
        """The ``bins[j]`` values of joint ``j`` (0-based), as :meth:`q` gives them."""
        base, top = self._base
        return np.minimum(base[j] + (self.origin[j] + np.arange(self.bins[j])) * self.step_size[j], top[j])

    def slab(self, start: int, stop: int) -> "Grid":
        """The joint-1 rows ``start .. stop - 1`` (at least two) of this grid as a grid of their
        own whose joint values, steps and neighbours equal this grid's bit for bit: state ``s``
        of the slab is state ``start * b2 * ... * bn + s`` here. A fill of the slab gives those
        rows' verdicts (the moves to row ``stop`` are the next slab's)."""
        if not (0 <= start and start + 2 <= stop <= self.bins[0]):
            raise ArmtwinError(f"a slab takes joint-1 rows start..stop-1 with 0 <= start, stop - start >= 2 and "
                               f"stop <= {int(self.bins[0])}; got {start}..{stop}")
        first, last = self.axis_values(0)[[start, stop - 1]]
        out = Grid([first, *self.lower[1:]], [last, *self.upper[1:]], [stop - start, *self.bins[1:]])
        out.step_size = self.step_size.copy()
        out.origin = self.origin + np.array([start] + [0] * (self.n_joints - 1))
        out.parent_key = self.parent_key or self.key()
        out._base = self._base
        out._whole = self.whole()
        return out

    def whole(self) -> "Grid":
        """The grid this one is a :meth:`slab` of (itself for a grid of its own)."""
        return self if self._whole is None else self._whole

    def nearest(self, q: ArrayLike) -> Any:
        """The flat state nearest (per joint) to joint values ``q`` (..., n); clipped to the grid:
        an int64 array of the leading shape, or an ``int`` for a single joint state."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape[-1:] != (self.n_joints,):
            raise ArmtwinError(f"joint values must end in a dimension of {self.n_joints}; got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ArmtwinError("joint values must be finite numbers")
        idx = np.rint((q - self.lower) / self.step_size).astype(np.int64)
        idx = np.clip(idx, 0, self.bins - 1)
        s = self.encode(idx)
        return s if s.ndim else int(s)      # pyright: ignore[reportReturnType]  (one state: an int)

    # -- transitions ---------------------------------------------------------------------
    def strides(self) -> np.ndarray:
        """Flat-index distance between neighbours along each joint."""
        return np.array([int(np.prod(self.bins[j + 1:])) for j in range(self.n_joints)], dtype=np.int64)

    def next_states(self) -> np.ndarray:
        """The deterministic transition array ``(n_states, 2 n)`` int32 (leaving = stay)."""
        s = np.arange(self.n_states, dtype=np.int64)
        idx = self.decode(s)
        out = np.empty((self.n_states, self.n_actions), dtype=np.int32)
        strides = self.strides()
        for j in range(self.n_joints):
            down_ok = idx[:, j] > 0
            up_ok = idx[:, j] < self.bins[j] - 1
            out[:, 2 * j] = np.where(down_ok, s - strides[j], s)
            out[:, 2 * j + 1] = np.where(up_ok, s + strides[j], s)
        return out

    def key(self) -> dict:
        """A JSON-able description (for hashes and files)."""
        key = {"lower": [float(v) for v in self.lower], "upper": [float(v) for v in self.upper],
               "bins": [int(b) for b in self.bins]}
        if self.parent_key is not None:
            key.update(slab_of=self.parent_key, origin=[int(v) for v in self.origin])
        return key

    def __eq__(self, other) -> bool:
        return isinstance(other, Grid) and self.key() == other.key()

    def __repr__(self) -> str:
        return f"Grid(lower={self.lower.tolist()}, upper={self.upper.tolist()}, bins={self.shape})"


# --------------------------------------------------------------------------- what a table costs
#: the largest transition table (grid states) armtwin builds, and what one state costs
MAX_TABLE_STATES = 50_000_000
TABLE_BYTES_PER_STATE = 400


def check_grid_cost(n_states: int, what: str, *, bytes_per_state: int = TABLE_BYTES_PER_STATE,
                    tables: int = 1) -> None:
    """Refuse, before any work, a grid whose table would not fit: the number of states and the
    estimated bytes against the limits (``MAX_TABLE_STATES``; half the machine's memory).
    ``tables``: how many fills this machine holds at once (local Dask workers and this process)."""
    need = int(n_states) * int(bytes_per_state) * int(tables)
    limit = _memory_limit_bytes()
    if n_states > MAX_TABLE_STATES or need > limit:
        at_once = f", {tables} tables at once" if tables > 1 else ""
        fewer = "fewer bins or fewer workers" if tables > 1 else "fewer bins"
        raise ArmtwinError(
            f"{what}: {n_states:,} grid states need about {_gib(need)} "
            f"({bytes_per_state} B per state{at_once}); the limit is {MAX_TABLE_STATES:,} states and {_gib(limit)} "
            f"(half this machine's memory); expected {fewer}")


#: what a fill costs besides its 400 B per state: B per state times the square of the interior
#: motion samples per state of the joint that needs the most (long moves: many samples, each one
#: harder to prune, held for every state at once), and s per check of one motion sample against
#: one obstacle or the ground on one core. Upper bounds measured on the shipped arms
#: (benchmarks/bench_fill_cost.py prints estimate / measured).
FILL_BYTES_PER_SQUARED_SAMPLES = 24
FILL_SECONDS_PER_CHECK = 10e-6
#: s per state times the square of all interior samples per state (long moves are hard to prune)
FILL_SECONDS_PER_SQUARED_SAMPLES = 3e-6
#: B a fill holds whatever its grid (the arm's model, the obstacle field, the twins)
FILL_FIXED_BYTES = 32 << 20
#: the longest fill armtwin starts (s on one core, as estimated): three hours
MAX_FILL_SECONDS = 3 * 3600.0
#: m added to a parameter set's summed lengths: how far any point of the arm (link radii, the
#: gripper) lies from a joint's axis at most
REACH_MARGIN_M = 0.1


def motion_samples_per_state(ps, grid: Grid, motion_resolution: float = 0.02) -> np.ndarray:
    """(n,) interior motion samples per grid state of each joint's moves, on average (a state
    at the upper end of a joint has no move up it): a move of one grid step displaces a point at
    most the step times the arm's reach (a revolute joint) or the step (a prismatic one), and the
    fill samples it every ``motion_resolution`` (:mod:`armtwin.rl.motion`). A family's reach is
    its summed lengths; a URDF robot's the bound of its model's solids
    (:func:`armtwin.rl.fill_reference.displacement_bounds`)."""
    n_j = grid.n_joints
    if getattr(ps, "kind", "family") == "family":
        reach = float(sum(abs(float(v)) for v in ps.lengths.values())) + REACH_MARGIN_M
        types = tuple(ps.joint_types)
        D = [float(grid.step_size[j]) * (1.0 if types[j] == "prismatic" else reach) for j in range(n_j)]
    else:
        from .fill_reference import displacement_bounds

        D = [float(d) for d in displacement_bounds(ps.model(), np.asarray(grid.step_size, dtype=float))]
    out = np.zeros(n_j)
    for j in range(n_j):
        n = max(0, int(np.ceil(D[j] / motion_resolution)) - 1)
        out[j] = n * (grid.bins[j] - 1) / grid.bins[j]
    return out


def fill_cost(ps, grid: Grid, obstacles: int = 0) -> dict:
    """What filling ``grid``'s table for ``ps`` among ``obstacles`` obstacles costs, estimated
    before any work: ``bytes`` (peak memory), ``checks`` (motion samples times obstacles and the
    ground), ``seconds`` (on one core) and ``samples`` (per state and joint)."""
    n = motion_samples_per_state(ps, grid)
    S = int(grid.n_states)
    per_state = TABLE_BYTES_PER_STATE + FILL_BYTES_PER_SQUARED_SAMPLES * float(n.max()) ** 2
    checks = S * (1.0 + float(n.sum())) * (int(obstacles) + 1)
    seconds = checks * FILL_SECONDS_PER_CHECK + S * FILL_SECONDS_PER_SQUARED_SAMPLES * float(n.sum()) ** 2
    return {"bytes": int(S * per_state) + FILL_FIXED_BYTES, "bytes_per_state": int(per_state), "checks": int(checks),
            "seconds": seconds, "samples": n}


def check_fill_cost(ps, grid: Grid, obstacles: int = 0, what: str | None = None, *, tables: int = 1) -> dict:
    """Refuse, before any work, a fill that would not fit in memory (:func:`check_grid_cost` with
    the estimated bytes per state, ``tables`` fills at once) or that would take more than
    :data:`MAX_FILL_SECONDS` on one core; returns the estimate (:func:`fill_cost`)."""
    what = what or f"bins {' x '.join(map(str, grid.shape))}"
    cost = fill_cost(ps, grid, obstacles)
    check_grid_cost(grid.n_states, what, bytes_per_state=max(TABLE_BYTES_PER_STATE, cost["bytes_per_state"]),
                    tables=tables)
    if cost["seconds"] > MAX_FILL_SECONDS:
        raise ArmtwinError(
            f"{what}: filling {grid.n_states:,} states among {obstacles:,} obstacles takes about "
            f"{cost['seconds'] / 3600:.1f} h on one core ({cost['checks']:.2g} checks of a motion sample against an "
            f"obstacle, {float(cost['samples'].sum()):.0f} motion samples per state); the limit is "
            f"{MAX_FILL_SECONDS / 3600:g} h; expected fewer obstacles (merge small ones), fewer states, or more bins "
            "on the coarse joints (shorter moves need fewer samples)")
    return cost


def check_table_grid(ps: "Robot", grid: Grid, obstacles: int = 0) -> None:
    """What every table fill checks before any work (build_table, the sampled fills, the
    environments through them): one grid axis per joint, the grid within ``ps``'s joint limits and
    a fill that fits and ends (:func:`check_fill_cost`; ``obstacles``: how many the scene holds)."""
    if grid.n_joints != len(ps.lower):
        raise ArmtwinError(f"grid has {grid.n_joints} joints; {ps.name} has {len(ps.lower)} "
                           f"({', '.join(ps.joint_names)})")
    if np.any(grid.lower < ps.lower - 1e-9) or np.any(grid.upper > ps.upper + 1e-9):
        raise ArmtwinError(f"grid {grid.lower.tolist()}..{grid.upper.tolist()} exceeds the joint limits "
                           f"{ps.lower.tolist()}..{ps.upper.tolist()}")
    check_fill_cost(ps, grid, obstacles)


def _memory_limit_bytes() -> int:
    import os

    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        total = 8 << 30
    return int(total // 2)


def _gib(n: int) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"
