"""Twins in other processes: a picklable :class:`TwinSpec`, and collision checks shared with a
worker process when a batch is large.

A PyBullet client does not pickle, so a worker builds its own twin from the parameter set's
TOML, the URDF text, the scene and the held-object radius.
"""

from __future__ import annotations

import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from multiprocessing import get_context

import numpy as np

from .scene import Scene, parse_scene

#: fewer checks than this run in this process only (starting a worker costs ~1.5 s)
PARALLEL_MIN_CHECKS = 200_000
_CHUNK = 16384


@dataclass(frozen=True)
class TwinSpec:
    """Everything needed to rebuild a twin in another process."""

    ps_toml: str
    urdf_text: str
    scene: Scene
    held_radius: float | None = None
    #: pairs the twin does not check (``Twin(unchecked=...)``)
    unchecked: tuple = ()

    def build(self):
        """A new :class:`~armtwin.twin.Twin` (its own DIRECT client) from this description."""
        from armtwin.urdf import parse_robot_toml

        from .twin import Twin

        ps = parse_robot_toml(self.ps_toml)
        path = None
        if self.urdf_text != ps.urdf():
            fd, path = tempfile.mkstemp(prefix="armtwin-", suffix=".urdf")
            with os.fdopen(fd, "w") as fh:
                fh.write(self.urdf_text)
        try:
            twin = Twin(ps, self.scene, urdf_path=path, unchecked=self.unchecked)
        finally:
            if path:
                os.unlink(path)
        if self.held_radius is not None:
            twin.set_held(self.held_radius)
        return twin

    def ground_only(self) -> "TwinSpec":
        """The same arm with the scene's ground plane only (no obstacles)."""
        gz = self.scene.ground_z
        text = f'name = "ground-only"\n[ground]\nz = {gz!r}\n' if gz is not None else 'name = "empty"\n'
        scene = parse_scene(text)
        # unchecked pairs with an obstacle left out go too; the links' and the ground's stay
        gone = {ob.name for ob in self.scene.obstacles}
        keep = tuple(p for p in self.unchecked if not set(p) & gone)
        return replace(self, scene=scene, unchecked=keep)


_WORKER: dict = {}


def _worker_init(spec: TwinSpec) -> None:
    _WORKER["twin"] = spec.build()


def _worker_check(Q) -> np.ndarray:
    return _WORKER["twin"].collides_unchecked(Q)


def _chunked(twin, Q, bar) -> np.ndarray:
    parts = []
    for a in range(0, len(Q), _CHUNK):
        parts.append(twin.collides_unchecked(Q[a:a + _CHUNK]))
        if bar is not None:
            bar.update(len(parts[-1]))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=bool)


def collides_parallel(twin, Q, workers: int = 2, bar=None) -> np.ndarray:
    """Collision flags for joint states ``Q`` (N, 3), limits assumed valid: checked in this
    process, plus one spawned worker for large batches. ``bar``: a tqdm-like progress bar."""
    Q = np.asarray(Q, dtype=float)
    if len(Q) == 0:
        return np.zeros(0, dtype=bool)
    saved = twin.q
    try:
        if workers > 1 and len(Q) >= PARALLEL_MIN_CHECKS:
            # the worker takes the second half while this process checks the first
            half = len(Q) // 2 + len(Q) // 8   # the worker starts ~1.5 s late
            with ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=_worker_init,
                                     initargs=(twin.spec(),)) as ex:
                fut = ex.submit(_worker_check, Q[half:])
                mine = _chunked(twin, Q[:half], bar)
                theirs = fut.result()
                if bar is not None:
                    bar.update(len(Q) - half)
            return np.concatenate([mine, theirs])
        return _chunked(twin, Q, bar)
    finally:
        if np.all(np.isfinite(saved)):
            twin.set_q(saved)
