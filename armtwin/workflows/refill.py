"""Tables of a corrected twin filled off the control thread: on the Dask cluster where one is
configured (:mod:`armtwin.rl.cluster`: the task carries the twin's description, a worker builds
the twin), else in one worker process of this machine (spawned once, kept for the run). Either way
the control loop's interpreter is not held by the fill; the table cache is read first and
written after (:mod:`armtwin.rl.cache`), so a twin seen before costs nothing.
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import threading
from functools import partial
from types import SimpleNamespace

from armtwin.errors import ArmtwinError

__all__ = ["Refiller"]


class Refiller:
    """Fill transition tables of twins described by ``(ps, scene, urdf_text, held_radius)``
    (:meth:`fill`) on ``client`` (a Dask client) or a worker process; ``cache_dir`` as
    :func:`armtwin.rl.build_table`'s (False: no cache)."""

    def __init__(self, client=None, cache_dir=None):
        self.client = client
        self.cache_dir = cache_dir
        self.fills = 0              # tables filled (not read from the cache)
        self.cached = 0
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._index = 0

    def _executor(self) -> concurrent.futures.ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = concurrent.futures.ProcessPoolExecutor(
                    max_workers=1, mp_context=multiprocessing.get_context("spawn"))
            return self._pool

    def fill(self, ps, scene, urdf_text: str, grid, held_radius: float | None = None):
        """The :class:`~armtwin.rl.Table` of ``grid`` for the twin of ``ps`` (its URDF
        ``urdf_text``) in ``scene``, holding an object of ``held_radius`` (m) or none."""
        from armtwin.rl.cache import cache_path, default_cache_dir, load_cached, save_cached, table_key
        from armtwin.rl.cluster import run_tasks
        from armtwin.rl.derive import grid_tcp
        from armtwin.rl.fill_tasks import FillTask, run_fill
        from armtwin.rl.transitions import Table
        from armtwin.twin.pool import TwinSpec

        facts = SimpleNamespace(urdf_text=urdf_text, params=ps, scene=scene, held_radius=held_radius,
                                unchecked_pairs=())
        key = table_key(facts, grid)
        tcp_fn = partial(grid_tcp, ps, grid)
        path = None
        if self.cache_dir is not False:
            path = cache_path(default_cache_dir() if self.cache_dir is None else self.cache_dir, key)
            if path.exists():
                table = load_cached(path, key, grid, tcp_fn)
                if table is not None:
                    self.cached += 1
                    return table
        with self._lock:
            self._index += 1
            index = self._index
        task = FillTask(TwinSpec(ps.to_toml(), urdf_text, scene, held_radius, ()), grid, index)
        if self.client is not None:
            results = list(run_tasks(run_fill, [task], self.client, progress=False, desc="refill"))
            fill = results[0][1]
        else:
            try:
                fill = self._executor().submit(run_fill, task).result()
            except concurrent.futures.process.BrokenProcessPool:
                raise ArmtwinError("the worker process filling the corrected twin's table died; expected it to "
                                   "finish (out of memory?)") from None
        table = Table(grid, collides=fill.collides(), motion_up=fill.motion_up(), tcp_fn=tcp_fn, key=key,
                      meta=dict(fill.meta))
        if path is not None:
            save_cached(path, table)
        self.fills += 1
        return table

    def close(self) -> None:
        """Stop the worker process (if one was started); idempotent."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
