"""Table fills as picklable tasks: one fill of a twin's table, or of one joint-1 slab of it.

A task carries a :class:`~armtwin.twin.pool.TwinSpec` (a PyBullet client does not pickle: the
process that runs the task builds its own twin from it), the grid (a slab is a
:meth:`~armtwin.rl.grid.Grid.slab`, whose joint values equal the full grid's bit for bit) and a
distinct index (``client.map`` would run tasks with identical inputs once). The result travels
compact: the verdicts bit-packed (:class:`PackedFill`). :func:`slab_tasks` cuts a large fill
into slabs and :func:`assemble_slabs` puts their rows back together: the same arrays as the
fill of the whole grid (``tests/test_rl_uncertainty.py`` checks it).
"""

from __future__ import annotations

from typing import Any

import threading
from dataclasses import dataclass

import numpy as np

from armtwin.errors import ArmtwinError

from .derive import motion_verdicts, pack, unpack
from .grid import Grid
from .motion import MOTION_RESOLUTION

__all__ = ["FillTask", "PackedFill", "RECHECK_MOVES", "RECHECK_STATES", "SLAB_MIN_STATES", "assemble_slabs",
           "check_fill", "recheck_fill", "run_fill", "slab_count", "slab_rows", "slab_tasks"]

#: of every fill a Dask worker returns, this many states and claimed-free moves are checked again
#: on this machine (sampled along a move at RECHECK_STEPS interior points) before the fill is used
RECHECK_STATES, RECHECK_MOVES, RECHECK_STEPS = 64, 64, 16
TRUST = "a scheduler and its workers must be trusted like code (docs/planning.md)"

#: a smaller fill is one task (a slab repeats the plane-state work, and starting a task costs too)
SLAB_MIN_STATES = 100_000
#: rows of joint 1 a slab holds at least
SLAB_MIN_ROWS = 4


@dataclass(frozen=True)
class FillTask:
    """Fill ``grid`` for the twin ``spec`` describes; ``index`` tells tasks apart (and orders them)."""

    spec: object            # armtwin.twin.pool.TwinSpec (typed loosely: no PyBullet import here)
    grid: Grid
    index: int
    motion_resolution: float = MOTION_RESOLUTION


@dataclass(frozen=True)
class PackedFill:
    """A filled table as it travels: ``collides`` (S,) and the motion proof ``motion_up`` (S, n)
    bit-packed (half a byte per state for three joints; the 2n motion verdicts derive from
    them), and the fill's provenance ``meta`` (JSON-able)."""

    index: int
    n_states: int
    collides_bits: np.ndarray
    motion_up_bits: np.ndarray
    meta: dict
    n_joints: int

    @property
    def nbytes(self) -> int:
        return int(self.collides_bits.nbytes + self.motion_up_bits.nbytes)

    def collides(self) -> np.ndarray:
        return unpack(self.collides_bits, (self.n_states,), "collides")

    def motion_up(self) -> np.ndarray:
        return unpack(self.motion_up_bits, (self.n_states, self.n_joints), "motion_up")

    def motion_collides(self, grid: Grid) -> np.ndarray:
        """(S, 2n): the table's motion verdicts (an end state collides, or the proof failed)."""
        return motion_verdicts(grid, self.collides(), self.motion_up())


_LOCAL = threading.local()      # the last twin this thread built, kept between tasks on a worker


def _twin_for(spec, keep: bool):
    cached = getattr(_LOCAL, "twin", None)
    if cached is not None and cached[0] == spec:
        return cached[1], False
    if cached is not None:
        cached[1].close()
        _LOCAL.twin = None
    twin = spec.build()
    if keep:
        _LOCAL.twin = (spec, twin)
    return twin, not keep


def run_fill(task: FillTask, keep: bool = False) -> PackedFill:
    """Fill ``task``'s table in this process (cache off, one process, no bar) and pack it.
    ``keep``: keep the twin for the next task with the same spec (a worker's slabs of one fill)."""
    from .table import build_table

    twin, close = _twin_for(task.spec, keep)
    try:
        table = build_table(twin, task.grid, cache_dir=False, progress=False, workers=1,
                            motion_resolution=task.motion_resolution)
    finally:
        if close:
            twin.close()
    if table.motion_up is None:       # build_table's tables carry their motion proof
        raise ArmtwinError("a filled table without its motion proof; expected one from build_table")
    return PackedFill(task.index, task.grid.n_states, pack(table.collides), pack(table.motion_up), dict(table.meta),
                      task.grid.n_joints)


def slab_count(grid: Grid, workers: int) -> int:
    """How many slabs a fill of ``grid`` is cut into for ``workers`` workers: two per worker (so
    a slow one does not hold the rest up), at least :data:`SLAB_MIN_ROWS` rows each, one below
    :data:`SLAB_MIN_STATES` states."""
    if grid.n_states < SLAB_MIN_STATES:
        return 1
    return max(1, min(2 * max(int(workers), 1), int(grid.bins[0]) // SLAB_MIN_ROWS))


def slab_rows(b1: int, chunks: int) -> list[tuple[int, int]]:
    """Joint-1 rows ``[(start, stop)]`` of ``chunks`` slabs covering ``b1`` rows (as even as can
    be, each with at least one row of its own)."""
    chunks = max(1, min(int(chunks), b1 - 1 if b1 > 2 else 1))
    edges = np.linspace(0, b1, chunks + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def slab_tasks(spec: Any, grid: Grid, chunks: int, *, first_index: int = 0,
               motion_resolution: float = MOTION_RESOLUTION) -> list[FillTask]:
    """One task per slab; a slab's grid holds its rows plus the next slab's first row (the moves
    across the cut are filled once, by the slab below it)."""
    b1 = int(grid.bins[0])
    out = []
    for k, (a, b) in enumerate(slab_rows(b1, chunks)):
        stop = min(b + 1, b1)
        start = min(a, stop - 2)
        out.append(FillTask(spec, grid.slab(start, stop), first_index + k, motion_resolution))
    return out


def assemble_slabs(grid: Grid, tasks: list[FillTask], results: dict[int, PackedFill]) -> tuple[np.ndarray, np.ndarray, dict]:
    """``(collides (S,), motion_up (S, n), meta)`` of ``grid`` from its slabs' results (keyed by
    task index; ``tasks`` from :func:`slab_tasks`, in order): each slab gives its own rows, the
    moves up from its last own row included. ``meta``: the first slab's, checks and refused
    moves (``motion_refused``) summed."""
    S, b1 = grid.n_states, int(grid.bins[0])
    P = S // b1
    collides = np.zeros(S, dtype=bool)
    motion_up = np.zeros((S, grid.n_joints), dtype=bool)
    done = np.zeros(b1, dtype=bool)
    refused = np.zeros(2, dtype=np.int64)      # moves the proof refused: a sample touched, unproven
    meta: dict = {}
    for task in tasks:
        res = results.get(task.index)
        if res is None:
            raise ArmtwinError(f"slab {task.index} of the fill has no result")
        start = int(task.grid.origin[0] - grid.origin[0])
        stop = start + int(task.grid.bins[0])
        rows = np.arange(start, stop if stop == b1 else stop - 1)    # the last row is the next slab's
        rows = rows[~done[rows]]
        done[rows] = True
        cells = (rows[:, None] * P + np.arange(P)).ravel()
        collides[cells] = res.collides()[cells - start * P]
        motion_up[cells] = res.motion_up()[cells - start * P]
        by_row = res.meta.get("motion_refused_rows")
        if by_row is not None:
            refused += np.asarray(by_row, dtype=np.int64).reshape(-1, 2)[rows - start].sum(axis=0)
        if not meta:
            meta = dict(res.meta)
        else:
            meta["twin_checks"] = int(meta.get("twin_checks", 0)) + int(res.meta.get("twin_checks", 0))
    if not done.all():
        raise ArmtwinError(f"the slabs leave joint-1 rows {np.flatnonzero(~done).tolist()} unfilled")
    meta["slabs"] = len(tasks)
    if meta.pop("motion_refused_rows", None) is not None:
        meta["motion_refused"] = {"contact": int(refused[0]), "unproven": int(refused[1])}
    return collides, motion_up, meta


def check_fill(task: FillTask, result) -> None:
    """Refuse a worker's result for ``task`` that is not its packed table: another type, another
    task's index or size, verdicts of the wrong dtype or length (one ArmtwinError)."""
    S = task.grid.n_states
    what = f"fill task {task.index + 1}"
    if not isinstance(result, PackedFill):
        raise ArmtwinError(f"a Dask worker returned {type(result).__name__} for {what}; expected its packed table of "
                           f"{S} states ({TRUST})")
    if not (isinstance(result.index, (int, np.integer)) and int(result.index) == task.index
            and isinstance(result.n_states, (int, np.integer)) and int(result.n_states) == S):
        raise ArmtwinError(f"a Dask worker returned the table of task {result.index!r} with {result.n_states!r} states "
                           f"for {what}; expected task {task.index} with {S} states ({TRUST})")
    n_j = task.grid.n_joints
    if not (isinstance(result.n_joints, (int, np.integer)) and int(result.n_joints) == n_j):
        raise ArmtwinError(f"a Dask worker returned a table of {result.n_joints!r} joints for {what}; expected {n_j} "
                           f"({TRUST})")
    for name, n in (("collides_bits", (S + 7) // 8), ("motion_up_bits", (n_j * S + 7) // 8)):
        a = getattr(result, name)
        if not isinstance(a, np.ndarray) or a.dtype != np.uint8 or a.shape != (n,):
            got = f"{a.dtype} of shape {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__
            raise ArmtwinError(f"a Dask worker's {what} holds {name} as {got}; expected {n} packed bytes ({TRUST})")
    if not isinstance(result.meta, dict):
        raise ArmtwinError(f"a Dask worker's {what} carries meta of type {type(result.meta).__name__}; expected a dict "
                           f"({TRUST})")


def recheck_fill(task: FillTask, fill: PackedFill, twin=None, *, seed: int = 0) -> None:
    """Check :data:`RECHECK_STATES` states and :data:`RECHECK_MOVES` moves the worker calls free
    of a remote ``fill`` again on this machine (``twin``: the task's own, else built from its spec):
    any disagreement is one ArmtwinError and the fill is not used. A worker that calls many
    colliding states free is caught; one flipped verdict among many may not be (the cluster is
    trusted; this catches broken or foreign workers, not a careful liar)."""
    grid = task.grid
    S = grid.n_states
    collides, motion_up = fill.collides(), fill.motion_up()
    rng = np.random.default_rng([seed, task.index])
    own = twin is None
    twin = task.spec.build() if own else twin       # type: ignore[attr-defined]
    try:
        states = np.sort(rng.choice(S, size=min(S, RECHECK_STATES), replace=False))
        mine = twin.check_batch(grid.q(states))[0]
        wrong = states[mine != collides[states]]
        if len(wrong):
            s = int(wrong[0])
            raise ArmtwinError(
                f"a Dask worker's fill task {task.index + 1} disagrees with this machine's twin at {len(wrong)} of "
                f"{len(states)} states checked again (state {s} at q={np.round(grid.q(s), 4).tolist()}: the worker "
                f"says {'collides' if collides[s] else 'free'}, the twin {'collides' if mine[states == s][0] else 'free'}); "
                f"its table is not used ({TRUST})")
        idx = grid.decode(np.arange(S))
        strides = grid.strides()
        moves = []
        for j in range(grid.n_joints):
            up = np.flatnonzero((idx[:, j] < grid.bins[j] - 1) & ~motion_up[:, j])
            up = up[~collides[up] & ~collides[up + strides[j]]]
            moves += [(int(a), j) for a in up]
        if not moves:
            return
        pick = rng.choice(len(moves), size=min(len(moves), RECHECK_MOVES), replace=False)
        t = np.arange(1, RECHECK_STEPS + 1) / (RECHECK_STEPS + 1)
        Q = []
        for k in pick:
            a, j = moves[int(k)]
            qa, qb = grid.q(a), grid.q(a + int(strides[j]))
            Q.append(qa[None, :] + t[:, None] * (qb - qa)[None, :])
        hit = twin.check_batch(np.concatenate(Q))[0].reshape(len(pick), RECHECK_STEPS).any(axis=1)
        if hit.any():
            a, j = moves[int(pick[int(np.flatnonzero(hit)[0])])]
            raise ArmtwinError(
                f"a Dask worker's fill task {task.index + 1} calls free {int(hit.sum())} of {len(pick)} moves checked "
                f"again that collide on this machine's twin (from state {a} along joint {j + 1}); its table is not "
                f"used ({TRUST})")
    finally:
        if own:
            twin.close()
