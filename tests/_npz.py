"""Editing npz files in tests: a stored file (policy, task) with some arrays changed or dropped."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def edited_npz(source, out, edits: dict | None = None, *, reseal: bool = True, **changes) -> Path:
    """Write to ``out`` the arrays of ``source`` (an npz path, or a dict of its arrays) with
    ``edits`` and ``changes``: name -> new array, or None to drop it. ``out`` may be ``source`` itself.
    ``reseal``: compute the file's checksum again over the edited arrays, as a deliberate edit
    would (so what is tested is the loader's other checks); False leaves the old checksum, as
    accidental damage does."""
    if isinstance(source, dict):
        data = dict(source)
    else:
        with np.load(source) as z:
            data = {k: z[k] for k in z.files}
    changes = {**(edits or {}), **changes}
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    if reseal and "checksum" in data and "checksum" not in changes:
        from armtwin.io import arrays_checksum

        try:
            data["checksum"] = np.array(arrays_checksum(data))
        except TypeError:             # an object array: no checksum covers it (the loader refuses it)
            pass
    np.savez_compressed(out, **data)
    return Path(out)
