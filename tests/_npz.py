"""Editing npz files in tests: a stored file (policy, task) with some arrays changed or dropped."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def edited_npz(source, out, **changes) -> Path:
    """Write to ``out`` the arrays of ``source`` (an npz path, or a dict of its arrays) with
    ``changes``: name -> new array, or None to drop it. ``out`` may be ``source`` itself."""
    if isinstance(source, dict):
        data = dict(source)
    else:
        with np.load(source) as z:
            data = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    np.savez_compressed(out, **data)
    return Path(out)
