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

__all__ = ["FillTask", "PackedFill", "SLAB_MIN_STATES", "assemble_slabs", "run_fill", "slab_count", "slab_rows",
           "slab_tasks"]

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
