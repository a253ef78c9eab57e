"""The twin's collision self-test (``armtwin check``)."""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

PRIMITIVES = {"box", "cylinder", "sphere"}


@dataclass(frozen=True)
class CheckResult:
    name: str
    ok: bool
    detail: str


def self_test(twin, samples: int = 2000, seed: int = 0) -> list[CheckResult]:
    """Checks that the twin's collision model is sound; each result says what it found."""
    ps = twin.params
    results = []
    home = ps.home
    hits = twin.contacts(home)
    results.append(CheckResult("home pose is collision-free", not hits,
                               f"q = {home.tolist()}" + (f"; contacts: {hits}" if hits else "")))
    links = sorted(twin.link_index, key=twin.link_index.get)
    all_pairs = {tuple(sorted(p)) for p in itertools.combinations(links, 2)}
    all_pairs |= {tuple(sorted((l, o))) for l in links for o in twin.obstacle_ids}
    checked = set(twin.checked_pairs)
    covered = checked | set(twin.allowed_pairs)
    uncovered = sorted(all_pairs - covered)
    results.append(CheckResult(
        "every pair is checked or allowed", not uncovered,
        f"{len(checked)} checked, {len(twin.allowed_pairs)} allowed ({', '.join('-'.join(p) for p in sorted(twin.allowed_pairs))})"
        + (f"; uncovered: {uncovered}" if uncovered else ""),
    ))
    root = ET.fromstring(twin.urdf_text)
    kinds = [g[0].tag for g in root.iter("geometry") if len(g)]
    bad = sorted({k for k in kinds if k not in PRIMITIVES})
    results.append(CheckResult("collision shapes are primitives", not bad,
                               f"{len(kinds)} shapes: {', '.join(sorted(set(kinds)))}" + (f"; not primitive: {bad}" if bad else "")))
    obstacles = twin.obstacle_kinds()
    if obstacles:   # which obstacles are solids (a link inside collides) and which only surfaces
        results.append(CheckResult("obstacles are solids or surfaces", True,
                                   "; ".join(f"{name}: {what}" for name, what in obstacles.items())))
    tcp_err = float(np.abs(twin.tcp(home) - ps.tcp(home)).max())
    results.append(CheckResult("twin TCP matches the symbolic model", tcp_err < 1e-6, f"max |difference| {tcp_err:.2e} m at home"))
    rng = np.random.default_rng(seed)
    Q = rng.uniform(ps.lower, ps.upper, size=(samples, ps.family.n_joints))
    collides, _ = twin.check_batch(Q)
    frac = float(collides.mean())
    results.append(CheckResult("random states: some free, some colliding", 0.0 < frac < 1.0,
                               f"{100 * frac:.1f} % of {samples} random states collide"))
    twin.set_q(home)
    return results
