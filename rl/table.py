"""Fill a grid's transition table from the twin.

For a grid of S states the table holds whether each state collides (exactly what
``twin.in_collision`` says) and whether the motion to each neighbour collides (an end state
collides, or its clearance proof failed, :mod:`armtwin.rl.motion`); next states and TCPs (the
URDF's kinematic chain, cross-checked against the twin) are derived, not stored. ``meta``
counts the moves between free states the proof refused (``motion_refused``: ``contact``, a
sample touched; ``unproven``, the arm passes within the proof's minimum travel). The strategy
depends on the arm: where the fast bounds engines can model it (three joints, primitive shapes:
:func:`fast_fill_applies`) :mod:`armtwin.rl.fill_rotational` for arms whose joint 1 turns the
whole arm about the vertical axis, :mod:`armtwin.rl.fill_generic` otherwise; any other arm (any
number of joints, meshes) gets the reference fill, :mod:`armtwin.rl.fill_reference`. Tables are
cached on disk (:mod:`armtwin.rl.cache`).
"""

from __future__ import annotations

import hashlib
import sys
from functools import partial

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.twin.geometry import rotational_structure

from .cache import cache_path, default_cache_dir, load_cached, save_cached, table_key
from .derive import chain_tcp, grid_tcp, states_q
from .fill_generic import fill_generic
from .fill_reference import fill_reference
from .fill_rotational import fill_rotational
from .grid import Grid, check_table_grid
from .motion import MOTION_RESOLUTION, refusals_by_row
from .transitions import Table

__all__ = ["FILLS", "MOTION_RESOLUTION", "build_table", "default_cache_dir", "fast_fill_applies", "table_key"]

#: the fills build_table chooses from ("auto": the fastest that can model the arm)
FILLS = ("auto", "fast", "reference")
_PRIMITIVES = ("box", "cylinder", "sphere")


def fast_fill_applies(twin) -> bool:
    """Whether the fast bounds engines can model the twin's arm: three revolute or prismatic
    joints on a chain that starts at the root, no joints held off the chain, and every link's
    collision shapes primitives (boxes, cylinders, spheres)."""
    m = twin.model
    return (m.nq == 3 and m.base == m.root and not m.held
            and all(t in ("revolute", "prismatic") for t in m.joint_types)
            and all(g.kind in _PRIMITIVES for lk in m.all_links for g in lk.collisions))


class FillBar:
    """The fill's tqdm bar over the grid's states: a total and an ETA from the start, up until the
    fill is done. The fill reports its PyBullet checks (at most one per state: the bounds decide
    the rest without one), so the bar never reaches its end before the fill does, and the ETA is
    an upper bound; :meth:`finish` completes it."""

    def __init__(self, states: int, *, disable: bool = False):
        from tqdm import tqdm

        self.bar = tqdm(total=int(states), unit="state", desc=f"filling the table ({states} states)",
                        file=sys.stderr, leave=False, disable=disable, dynamic_ncols=True)

    def update(self, n: int) -> None:
        total = self.bar.total or 0
        room = total - 1 - self.bar.n            # the last state counts when the fill is done
        if room > 0:
            self.bar.update(max(0, min(int(n), room)))

    def finish(self) -> None:
        self.bar.update((self.bar.total or 0) - self.bar.n)

    def close(self) -> None:
        self.bar.close()


def build_table(twin, grid: Grid, *, cache_dir=None, progress=None, workers: int = 2,
                motion_resolution: float = MOTION_RESOLUTION, motions: bool = True, fill: str = "auto") -> Table:
    """The goal-independent :class:`Table` of ``grid`` for ``twin`` (scene and held object
    included). ``cache_dir``: a folder, None for the default (``$XDG_CACHE_HOME/armtwin`` or
    ``~/.cache/armtwin``), or False to disable the cache. ``progress``: None shows a tqdm bar
    on a TTY for large fills. ``workers``: processes for the PyBullet checks (this one counts).
    ``motions=False`` skips the motion checks (no motion collides but at colliding ends; never
    cached). ``fill``: "auto", "fast" (the bounds engines; ArmtwinError where they cannot model
    the arm) or "reference" (:mod:`armtwin.rl.fill_reference`; never cached, always computed)."""
    ps = twin.params
    check_table_grid(ps, grid, len(twin.scene.obstacles))
    if fill not in FILLS:
        raise ArmtwinError(f"fill must be one of {', '.join(FILLS)}; got {fill!r}")
    fast = fast_fill_applies(twin)
    if fill == "fast" and not fast:
        raise ArmtwinError(f"the fast table fill cannot model {ps.name} ({ps.nq} joints; it needs three revolute "
                           "or prismatic joints and primitive collision shapes); expected fill='reference'")
    use_reference = fill == "reference" or not fast
    if fill == "reference":
        cache_dir = False
    if not motion_resolution > 0:
        raise ArmtwinError(f"motion_resolution must be > 0 m; got {motion_resolution}")
    tcp_fn = partial(grid_tcp, ps, grid)
    key = table_key(twin, grid, motion_resolution)
    path = None
    if cache_dir is not False and motions:
        path = cache_path(default_cache_dir() if cache_dir is None else cache_dir, key)
        if path.exists():
            cached = load_cached(path, key, grid, tcp_fn)
            if cached is not None:
                return cached
    S = grid.n_states
    probe = np.linspace(0, S - 1, min(S, 16)).astype(np.int64)
    saved = twin.q
    twin_tcp = twin.check_batch(grid.q(probe))[1]
    model_tcp = chain_tcp(ps, grid.q(probe))
    if np.abs(twin_tcp - model_tcp).max() > 1e-5:
        raise ArmtwinError(f"the twin's URDF does not match parameter set {ps.name}: their TCPs differ by "
                           f"{np.abs(twin_tcp - model_tcp).max():.3g} m; expected the URDF written for it")
    bar = None
    show = (sys.stderr.isatty() and S >= 50_000) if progress is None else bool(progress)
    if show:
        bar = FillBar(S, disable=not sys.stderr.isatty() and progress is None)
    try:
        symmetric = not use_reference and rotational_structure(twin)
        if use_reference:
            result = fill_reference(twin, grid, None, motions, motion_resolution, workers, bar)
        elif symmetric:
            result = fill_rotational(twin, grid, None, motions, motion_resolution, workers, bar)
        else:
            result = fill_generic(twin, grid, states_q(grid), motions, motion_resolution, workers, bar)
        collides, motion_up, checks, n, need, touch = result
        if bar is not None:
            bar.finish()
    finally:
        if bar is not None:
            bar.close()
        if np.all(np.isfinite(saved)):
            twin.set_q(saved)
    meta = {"robot": ps.name, "urdf_hash": hashlib.sha256(twin.urdf_text.encode()).hexdigest(),
            "scene_hash": twin.scene.hash(), "scene_name": twin.scene.name, "held": twin.held_radius,
            "twin_checks": int(checks), "plane_symmetry": bool(symmetric), "motion_samples": [int(v) for v in n],
            "fill": "reference" if use_reference else "fast", "joint_names": list(ps.joint_names),
            "motion_resolution": motion_resolution}
    meta["motion_margins"] = [float(v) for v in need]
    if motions:
        rows = refusals_by_row(grid, motion_up, touch)
        meta["motion_refused"] = {"contact": int(rows[:, 0].sum()), "unproven": int(rows[:, 1].sum())}
        if grid.parent_key is not None:          # a slab: its rows are put together with the others'
            meta["motion_refused_rows"] = rows.tolist()
    table = Table(grid, collides=collides, motion_up=motion_up, tcp_fn=tcp_fn, key=key, meta=meta)
    if path is not None:
        save_cached(path, table)
    return table

