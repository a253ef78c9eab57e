"""Collision probabilities from the lengths' uncertainty, and plans that avoid what is likely to
collide.

After identification each length is known only to a standard error (a parameter set's
``[uncertainty]``, :class:`~armtwin.urdf.LengthUncertainty`). A state that is free in the
nominal twin may collide on the real arm. Here ``K`` twins are drawn from that covariance
(seeded), a table is filled for each, and every state and motion is labelled with the fraction of
sampled twins in which it collides:

- :func:`draw_lengths` / :func:`sampled_sets`: the draws (``p + L z``, ``L`` the factor of the
  covariance, ``z`` standard normal from ``numpy.random.default_rng(seed)``). A length with
  standard error 0 keeps its value exactly, so with every sigma 0 all K tables are the nominal
  one.
- :func:`collision_probabilities`: the Python API. One fill per sampled twin, as tasks
  (:mod:`armtwin.rl.fill_tasks`) on a Dask client or, with ``client=None``, in this process
  (:mod:`armtwin.rl.cluster`). The counts are whole numbers, so the probabilities do not depend
  on the order in which the fills finish or on how many workers ran them.
- :func:`robust_table`: a table in which every state and motion whose probability exceeds a
  threshold collides: the planners then treat them as failures (``train --robust P``).
- :func:`state_probabilities`, :func:`path_probabilities` and :func:`uncertain_count`: the
  probabilities of a few states (a plan's path and its moves) without filling tables, for
  reports.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

from .fill_tasks import FillTask, PackedFill, run_fill
from .grid import Grid, check_table_grid
from .motion import MOTION_RESOLUTION
from .transitions import Table

if TYPE_CHECKING:
    from armtwin.twin import Twin
    from armtwin.urdf import ParameterSet

__all__ = ["CollisionProbabilities", "MAX_SAMPLES", "accumulate", "collision_probabilities", "draw_lengths",
           "fill_tables", "path_probabilities", "remote_check", "robust_table", "sample_tasks", "sampled_sets", "state_probabilities",
           "uncertain_count"]

#: at most this many sampled twins (the counts are uint16)
MAX_SAMPLES = 10_000


@dataclass
class CollisionProbabilities:
    """The fraction of ``samples`` sampled twins in which each state (``state``, (S,)) and each
    move (``motion``, (S, 2 nq), the move's end states included) collides, float32 in 0..1;
    ``lengths`` (K, n): the draws, in the family's parameter order."""

    state: np.ndarray
    motion: np.ndarray
    samples: int
    seed: int
    lengths: np.ndarray

    def uncertain(self) -> np.ndarray:
        """(S,) bool: states that collide in some sampled twins but not in all."""
        return (self.state > 0) & (self.state < 1)


def _check_samples(samples) -> int:
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 1 <= samples <= MAX_SAMPLES:
        raise ArmtwinError(f"samples must be a whole number 1..{MAX_SAMPLES}; got {samples!r}")
    return int(samples)


def draw_lengths(ps: "ParameterSet", samples: int, seed: int = 0) -> np.ndarray:
    """(K, n) lengths drawn from ``ps.uncertainty`` around ``ps.p`` (seeded). The covariance is
    factored as ``D R D`` (``D`` the standard errors, ``R`` the correlations of the uncertain
    lengths, Cholesky where it is definite, else its eigen-decomposition)."""
    samples = _check_samples(samples)
    unc = ps.uncertainty
    if unc is None:
        raise ArmtwinError(f"{ps.name} has no [uncertainty]; expected the lengths' standard errors (identify "
                           "--write-params writes them; --set uncertainty.std.l2=0.002 sets one by hand)")
    cov = np.asarray(unc.covariance, dtype=float)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    z = np.random.default_rng(seed).standard_normal((samples, len(std)))
    delta = np.zeros_like(z)
    pos = np.flatnonzero(std > 0)
    if len(pos):
        corr = cov[np.ix_(pos, pos)] / np.outer(std[pos], std[pos])
        try:
            factor = np.linalg.cholesky(corr)
        except np.linalg.LinAlgError:       # perfectly correlated lengths: semi-definite
            w, v = np.linalg.eigh(corr)
            factor = v * np.sqrt(np.clip(w, 0.0, None))
        delta[:, pos] = (z[:, pos] @ factor.T) * std[pos]
    return ps.p[None, :] + delta


def sampled_sets(ps: "ParameterSet", samples: int, seed: int = 0) -> list:
    """The K parameter sets of :func:`draw_lengths` (no uncertainty of their own). A draw that
    leaves a length implausible is an ArmtwinError naming it."""
    names = ps.family.param_names
    exact = ps.with_uncertainty(None)
    out = []
    for k, p in enumerate(draw_lengths(ps, samples, seed)):
        try:
            out.append(exact.with_lengths(dict(zip(names, map(float, p)))))
        except ArmtwinError as exc:
            raise ArmtwinError(f"sampled twin {k + 1} of {samples} (seed {seed}) is not a valid robot ({exc}); "
                               f"expected standard errors small against the lengths") from None
    return out


def _spec(ps, scene, held_radius):
    from armtwin.twin.pool import TwinSpec

    return TwinSpec(ps.to_toml(), ps.urdf(), scene, held_radius)


def sample_tasks(ps: "ParameterSet", scene: Any, grid: Grid, samples: int, seed: int = 0, *, held_radius: float | None = None,
                 motion_resolution: float = MOTION_RESOLUTION, first_index: int = 0) -> list[FillTask]:
    """One fill task per sampled twin (indices ``first_index ..``)."""
    return [FillTask(_spec(p, scene, held_radius), grid, first_index + k, motion_resolution)
            for k, p in enumerate(sampled_sets(ps, samples, seed))]


def accumulate(grid: Grid) -> tuple[Callable[[PackedFill], None], Callable[..., CollisionProbabilities]]:
    """Counters for the packed fills of ``grid``: ``add(PackedFill)`` and ``result(samples, seed,
    lengths)``. Whole numbers: the order the fills are added in does not change the result."""
    n_states = grid.n_states
    state = np.zeros(n_states, dtype=np.uint16)
    motion = np.zeros((n_states, grid.n_actions), dtype=np.uint16)
    seen = []

    def add(fill: PackedFill) -> None:
        state[:] += fill.collides()
        motion[:] += fill.motion_collides(grid)
        seen.append(fill.index)

    def result(samples: int, seed: int, lengths) -> CollisionProbabilities:
        if len(seen) != samples:
            raise ArmtwinError(f"{len(seen)} of {samples} sampled fills arrived; expected all")
        k = np.float32(samples)
        return CollisionProbabilities(state.astype(np.float32) / k, motion.astype(np.float32) / k, samples,
                                      seed, np.asarray(lengths, dtype=float))

    return add, result


def collision_probabilities(ps: "ParameterSet", scene: Any, grid: Grid, samples: int, *, seed: int = 0, client: Any = None,
                            held_radius: float | None = None, motion_resolution: float = MOTION_RESOLUTION,
                            progress: bool | None = None) -> CollisionProbabilities:
    """The collision probabilities of every state and move of ``grid`` for ``ps`` (with its
    ``[uncertainty]``) in ``scene``: ``samples`` tables of twins drawn from the covariance
    (``seed``), filled on ``client`` (a ``distributed.Client``, e.g. from
    :func:`armtwin.rl.cluster.open_client`) or, with None, one after another in this process.
    The same arrays either way. ``progress``: None shows a bar over the fills on a TTY."""
    from armtwin.twin.scene import robot_scene

    from .cluster import run_tasks

    scene = robot_scene(scene, ps)
    check_table_grid(ps, grid, len(scene.obstacles))
    tasks = sample_tasks(ps, scene, grid, samples, seed, held_radius=held_radius, motion_resolution=motion_resolution)
    add, result = accumulate(grid)
    for _, fill in run_tasks(run_fill, tasks, client, progress=progress, desc="sampled twins",
                             check=remote_check(None, seed), **({"keep": True} if client is not None else {})):
        add(fill)
    return result(len(tasks), seed, draw_lengths(ps, samples, seed))


def remote_check(twin: "Twin | None", seed: int = 0) -> Callable:
    """``check(task, fill)`` for :func:`~armtwin.rl.cluster.run_tasks`: a worker's fill is its
    task's packed table (:func:`~armtwin.rl.fill_tasks.check_fill`), and a sample of its verdicts
    holds on this machine (:func:`~armtwin.rl.fill_tasks.recheck_fill`, on ``twin`` for the
    tasks of its spec, on a twin built from the spec for the others)."""
    from .fill_tasks import check_fill, recheck_fill

    spec = None if twin is None else twin.spec()

    def check(task, fill) -> None:
        check_fill(task, fill)
        recheck_fill(task, fill, twin if spec is not None and task.spec == spec else None, seed=seed)

    return check


def fill_tables(twin: "Twin", grid: Grid, samples: int = 0, *, uncertainty: Any = None, seed: int = 0, client: Any = None,
                chunks: int = 1, cache_dir: Any = None, progress: bool | None = None) -> tuple[Table, CollisionProbabilities | None]:
    """The nominal :class:`Table` of ``grid`` for ``twin`` and, with ``samples``, the collision
    probabilities of ``samples`` twins drawn from ``uncertainty`` (a
    :class:`~armtwin.urdf.LengthUncertainty`; default ``twin.params.uncertainty``) around its
    lengths. Every fill is a task on ``client`` (the nominal one cut into ``chunks`` joint-1 slabs)
    or, with None, runs in this process, under one progress bar; the nominal table comes from the
    table cache when it is there and goes into it otherwise (``cache_dir`` as
    :func:`~armtwin.rl.table.build_table`'s). Without a client or samples this is ``build_table``."""
    from functools import partial

    from .cache import cache_path, default_cache_dir, load_cached, save_cached, table_key
    from .cluster import run_tasks
    from .derive import grid_tcp
    from .fill_tasks import assemble_slabs, slab_tasks
    from .table import build_table

    from armtwin.urdf import require_family

    ps = twin.params
    fam_ps = require_family(ps, "sampled twins (a family's length uncertainty)") if samples else None
    if fam_ps is not None and uncertainty is None and fam_ps.uncertainty is None:
        draw_lengths(fam_ps, samples)                   # the error that says how to give one
    check_table_grid(ps, grid, len(twin.scene.obstacles))
    if client is None and not samples:
        return build_table(twin, grid, cache_dir=cache_dir, progress=progress), None
    key = table_key(twin, grid, MOTION_RESOLUTION)
    path = None if cache_dir is False else cache_path(default_cache_dir() if cache_dir is None else cache_dir, key)
    tcp_fn = partial(grid_tcp, ps, grid)
    table = load_cached(path, key, grid, tcp_fn) if path is not None and path.exists() else None
    nominal = [] if table is not None else (
        slab_tasks(twin.spec(), grid, chunks) if chunks > 1 else [FillTask(twin.spec(), grid, 0)])
    sampled = None if fam_ps is None else fam_ps if uncertainty is None else fam_ps.with_uncertainty(uncertainty)
    extra = sample_tasks(sampled, twin.scene, grid, samples, seed, held_radius=twin.held_radius,
                         first_index=len(nominal)) if sampled is not None else []
    add, result = accumulate(grid)
    parts: dict[int, PackedFill] = {}
    for i, fill in run_tasks(run_fill, nominal + extra, client, progress=progress, desc="table fills",
                             check=remote_check(twin, seed), **({"keep": True} if client is not None else {})):
        if i < len(nominal):
            parts[fill.index] = fill
        else:
            add(fill)
    if table is None:
        if len(nominal) == 1:
            collides, motion_up, meta = parts[0].collides(), parts[0].motion_up(), parts[0].meta
        else:
            collides, motion_up, meta = assemble_slabs(grid, nominal, parts)
        table = Table(grid, collides=collides, motion_up=motion_up, tcp_fn=tcp_fn, key=key, meta=meta)
        if path is not None:
            save_cached(path, table)
    probs = result(samples, seed, draw_lengths(sampled, samples, seed)) if sampled is not None else None
    return table, probs


def robust_table(table: Table, probabilities: CollisionProbabilities, threshold: float = 0.0) -> Table:
    """``table`` with every state and move whose collision probability exceeds ``threshold``
    (0..1; 0: anything that collides in some sampled twin) marked colliding, so the planners treat
    entering it as a failure."""
    threshold = float(threshold)
    if not 0.0 <= threshold <= 1.0:
        raise ArmtwinError(f"robust threshold must be a probability 0..1; got {threshold}")
    S = table.n_states
    if probabilities.state.shape != (S,) or probabilities.motion.shape != (S, table.grid.n_actions):
        raise ArmtwinError(f"collision probabilities of shape {probabilities.state.shape} do not fit a table of "
                           f"{S} states")
    collides = table.collides | (probabilities.state > threshold)
    motion = table.motion_collides | (probabilities.motion > threshold)
    own = np.arange(S, dtype=np.int32)[:, None]
    motion &= table.next_state != own            # a stay never collides
    meta = dict(table.meta, robust_threshold=threshold, samples=probabilities.samples)
    return Table(table.grid, table.next_state, collides, motion, table.tcp, key="", meta=meta)


def state_probabilities(ps: "ParameterSet", scene: Any, Q: ArrayLike, samples: int, seed: int = 0, *, held_radius: float | None = None) -> np.ndarray:
    """(N,) float: the fraction of ``samples`` sampled twins (as :func:`draw_lengths`) in which each
    joint state of ``Q`` (N, nq) collides; checked in this process (a path's states, not a grid)."""
    Q = np.asarray(Q, dtype=float).reshape(-1, ps.nq)
    hits = np.zeros(len(Q))
    for p in sampled_sets(ps, samples, seed):
        hits += _checks(p, scene, held_radius, Q)
    return hits / samples


def path_probabilities(ps: "ParameterSet", scene: Any, path_q: ArrayLike, samples: int, seed: int = 0, *, per_move: int = 8,
                       held_radius: float | None = None) -> np.ndarray:
    """(N,) float: for each state of the joint path ``path_q`` (N, nq), the fraction of sampled
    twins in which it, or the straight move from it to the next state (``per_move`` samples
    along it), collides."""
    P = np.asarray(path_q, dtype=float).reshape(-1, ps.nq)
    if len(P) == 0:
        return np.zeros(0)
    t = np.arange(per_move) / per_move
    dense = np.concatenate([P[:-1, None, :] + t[None, :, None] * (P[1:] - P[:-1])[:, None, :], P[-1:, None, :]
                            .repeat(per_move, axis=1)]).reshape(-1, ps.nq)
    Q, inverse = np.unique(dense, axis=0, return_inverse=True)
    hits = np.zeros(len(P))
    for p in sampled_sets(ps, samples, seed):
        col = _checks(p, scene, held_radius, Q)[inverse.reshape(-1)].reshape(len(P), per_move)
        hits += col.any(axis=1)
    return hits / samples


def _checks(ps, scene, held_radius, Q) -> np.ndarray:
    from armtwin.twin import Twin

    with Twin(ps, scene) as twin:
        if held_radius is not None:
            twin.set_held(held_radius)
        return twin.check_batch(Q)[0]


def uncertain_count(probability: ArrayLike) -> int:
    """How many of these probabilities are neither 0 nor 1."""
    p = np.asarray(probability)
    return int(np.count_nonzero((p > 0) & (p < 1)))

