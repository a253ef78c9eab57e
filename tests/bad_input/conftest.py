"""Helpers for the bad-input tests: run the command line in-process and check the one-line error."""

from __future__ import annotations

import pytest


@pytest.fixture
def cli(capsys):
    """``cli(*argv, status=2)`` runs ``armtwin.cli.main(argv)`` in this process and returns
    ``(stdout, stderr)``; it asserts the exit status (``status=None``: any) and, for status 2, that stderr is exactly
    one ``armtwin: error: ...`` line (no traceback, no library log lines)."""
    from armtwin.cli import main

    def run(*argv, status: int | None = 2):
        capsys.readouterr()
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        assert status is None or code == status, (argv, code, out, err)     # None: any status
        if status == 2:
            lines = err.splitlines()
            assert len(lines) == 1 and lines[0].startswith("armtwin: error: "), err
            assert "Traceback" not in err
        return out, err

    return run


@pytest.fixture
def child_env():
    """The environment for ``python -m armtwin`` in a subprocess: this checkout first on the path."""
    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    return dict(os.environ, PYTHONUNBUFFERED="1",
                PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p))
