"""The on-disk cache of transition tables, keyed by sha256 of everything a table depends on
(URDF, parameter set, scene, grid, held-object radius, motion resolution).

An entry (``table-<key>.npz``, uncompressed) holds the collision verdicts and the motion proof
as packed bits, the key, the provenance and a sha256 over all of them: next states, the 2n
motion verdicts and the TCPs are derived on load (:mod:`armtwin.rl.derive`), so an entry at 1M
states is ~0.5 MB. A damaged, altered or older entry is rebuilt, never trusted; a read-only
cache folder is not an error. Temporary files a crashed writer left behind are swept.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write

from .derive import pack, unpack
from .grid import Grid
from .motion import MOTION_RESOLUTION
from .transitions import Table

CACHE_VERSION = "armtwin-table-6"   # 6: the tight motion proof (bisected, per-move displacement), thin solids; closed meshes solid, the ground a half-space
#: a temporary file older than this (s) belongs to a writer that died
STALE_TMP_SECONDS = 600.0
_ARRAYS = ("collides", "motion_up")


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "armtwin"


def table_key(twin, grid: Grid, motion_resolution: float = MOTION_RESOLUTION) -> str:
    """sha256 over everything the table depends on."""
    desc = {"version": CACHE_VERSION, "urdf": hashlib.sha256(twin.urdf_text.encode()).hexdigest(),
            "params": twin.params.to_toml(), "scene": twin.scene.hash(), "grid": grid.key(),
            "held": twin.held_radius, "motion_resolution": motion_resolution}
    unchecked = sorted(getattr(twin, "unchecked_pairs", ()))
    if unchecked:                    # pairs the twin does not check change every verdict about them
        desc["unchecked"] = unchecked
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()


def cache_path(cache_dir, key) -> Path:
    if isinstance(cache_dir, bool) or not isinstance(cache_dir, (str, os.PathLike)):
        raise ArmtwinError(f"cache_dir is {cache_dir!r}; expected a folder (a path), None for the default cache "
                           "or False for none")
    return Path(cache_dir) / f"table-{key[:40]}.npz"


def _checksum(key: str, meta: str, arrays: dict) -> str:
    h = hashlib.sha256(CACHE_VERSION.encode())
    for part in (key, meta):
        h.update(len(part).to_bytes(8, "little") + part.encode())
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def load_cached(path: Path, key: str, grid: Grid, tcp_fn) -> Table | None:
    """The table stored at ``path`` for ``key``, or None when there is none, or it is damaged,
    altered (its checksum disagrees) or of another format."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if sorted(z.files) != sorted(("version", "key", "meta", "checksum") + _ARRAYS):
                return None
            data = {k: z[k] for k in z.files}
        if str(data["version"]) != CACHE_VERSION or str(data["key"]) != key:
            return None
        meta_text = str(data["meta"])
        if str(data["checksum"]) != _checksum(key, meta_text, data):
            return None
        meta = json.loads(meta_text)
        if not isinstance(meta, dict):
            return None
        S = grid.n_states
        return Table(grid, collides=unpack(data["collides"], (S,), "collides"),
                     motion_up=unpack(data["motion_up"], (S, grid.n_joints), "motion_up"), tcp_fn=tcp_fn, key=key, meta=meta)
    except Exception:   # a damaged cache entry is rebuilt, never trusted
        return None


def save_cached(path: Path, table: Table) -> None:
    """Store a table of the grid's own moves (its motion proof and verdicts) under its key."""
    if table.motion_up is None:
        raise ArmtwinError("only a table filled by the twin (with its motion proof) is cached")
    meta_text = json.dumps(table.meta, sort_keys=True)
    arrays = {"collides": pack(table.collides), "motion_up": pack(table.motion_up)}
    buf = io.BytesIO()
    entries: dict[str, Any] = {"version": np.array(CACHE_VERSION), "key": np.array(table.key),
                               "meta": np.array(meta_text),
                               "checksum": np.array(_checksum(table.key, meta_text, arrays)), **arrays}
    np.savez(buf, **entries)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        sweep_stale(path.parent)
        atomic_write(path, buf.getvalue())
    except (OSError, ArmtwinError):
        pass   # a read-only cache is not an error


def sweep_stale(folder: Path, max_age: float = STALE_TMP_SECONDS) -> int:
    """Remove the temporary files (``.table-*.tmp``) that writers which died left in the cache
    folder; returns how many. Files younger than ``max_age`` may still be written and stay."""
    removed = 0
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for e in entries:
        if not (e.name.startswith(".table-") and e.name.endswith(".tmp")):
            continue
        try:
            if e.is_file(follow_symlinks=False) and now - e.stat(follow_symlinks=False).st_mtime > max_age:
                os.unlink(e.path)
                removed += 1
        except OSError:
            continue
    return removed
