"""Import pybullet without its build-time banner on stderr (it would precede every CLI line)."""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator


def _import_quietly():
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (embedded interpreters)
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


pb = _import_quietly()


@contextlib.contextmanager
def quiet_output() -> Iterator[None]:
    """PyBullet's C-level messages (``b3Warning: Bad inertia tensor ...`` while loading a URDF)
    go to the process's stdout and stderr; inside this block they go nowhere, so a command's
    output (``fk --json``) stays clean."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = (os.dup(1), os.dup(2))
    except (OSError, ValueError, AttributeError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
