"""Checks against a real arm: run with ``pytest --hardware`` beside the arm (skipped otherwise).

Set the arm to use with environment variables:

- HEBI: ``ARMTWIN_HEBI_NAMES=J1,J2,J3`` (base to tip) and optionally ``ARMTWIN_HEBI_FAMILY``
  (default ``Arm``);
- Makeblock: ``ARMTWIN_MAKEBLOCK_PORT=/dev/ttyUSB0``.

A hardware run without the variable for an arm fails and says which variable is missing. The
tests only read feedback (mirroring); they never command the arm.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from armtwin.urdf import load_robot

pytestmark = pytest.mark.hardware


def _env(name: str) -> str:
    value = os.environ.get(name)
    assert value, f"set {name} to run this hardware test (see this module's docstring)"
    return value


def _mirror_a_second(backend, ps):
    from armtwin.bridge import mirror
    from armtwin.twin import Twin

    with Twin(ps, "default") as twin, backend:
        stats = mirror(backend, twin, rate_hz=50.0, duration_s=1.0)
    return stats


def test_hebi_arm_feedback_mirrors_onto_the_twin():
    from armtwin.bridge.hebi_backend import HebiBackend

    ps = load_robot("hebi-rrr")
    names = [n.strip() for n in _env("ARMTWIN_HEBI_NAMES").split(",")]
    backend = HebiBackend(ps, family=os.environ.get("ARMTWIN_HEBI_FAMILY", "Arm"), names=names)
    summary = _mirror_a_second(backend, ps).summary()
    assert summary["samples"] >= 40
    assert summary["invalid"] <= 0.1 * summary["samples"]
    assert summary["dropped"] == 0


def test_makeblock_arm_answers_and_mirrors():
    from armtwin.bridge.makeblock import MakeblockBackend

    ps = load_robot("makeblock-rrp")
    backend = MakeblockBackend(ps, _env("ARMTWIN_MAKEBLOCK_PORT"))
    backend.connect()
    try:
        state = backend.read()
        assert state.valid and np.all(np.isfinite(state.q))
    finally:
        backend.close()
    summary = _mirror_a_second(MakeblockBackend(ps, os.environ["ARMTWIN_MAKEBLOCK_PORT"]), ps).summary()
    assert summary["samples"] >= 20 and summary["dropped"] == 0
