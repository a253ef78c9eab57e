"""The twin's collision self-test (``armtwin check``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import itertools
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

if TYPE_CHECKING:
    from .twin import Twin

PRIMITIVES = {"box", "cylinder", "sphere"}


@dataclass(frozen=True)
class CheckResult:
    name: str
    ok: bool
    detail: str


def self_test(twin: "Twin", samples: int = 2000, seed: int = 0) -> list[CheckResult]:
    """Checks that the twin's collision model is sound; each result says what it found."""
    ps = twin.params
    results = []
    home = ps.home
    hits = twin.contacts(home)
    results.append(CheckResult("home pose is collision-free", not hits,
                               f"q = {home.tolist()}" + (f"; contacts: {hits}" if hits else "")))
    links = sorted(twin.link_index, key=lambda name: twin.link_index[name])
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
    family = ps.kind == "family"
    if twin.touching_pairs:
        results.append(CheckResult(
            "pairs in contact at every sampled pose are excluded", True,
            f"{len(twin.touching_pairs)} (as an SRDF's disable_collisions): "
            + ", ".join("-".join(p) for p in twin.touching_pairs)))
    root = ET.fromstring(twin.urdf_text)
    kinds = [g[0].tag for c in root.iter("collision") for g in c.iter("geometry") if len(g)]
    bad = sorted({k for k in kinds if k not in PRIMITIVES})
    if family:      # the generated URDFs must stay primitives (the table builder's bounds rely on them)
        results.append(CheckResult("collision shapes are primitives", not bad, f"{len(kinds)} shapes: "
                                   f"{', '.join(sorted(set(kinds)))}" + (f"; not primitive: {bad}" if bad else "")))
    else:
        results.append(CheckResult("collision shapes load", True, f"{len(kinds)} shapes: {', '.join(sorted(set(kinds)))}"
                                   + ("; meshes collide as their convex hulls" if "mesh" in kinds else "")))
    obstacles = twin.obstacle_kinds()
    if obstacles:   # which obstacles are solids (a link inside collides) and which only surfaces
        results.append(CheckResult("obstacles are solids or surfaces", True,
                                   "; ".join(f"{name}: {what}" for name, what in obstacles.items())))
    tcp_err = float(np.abs(twin.tcp(home) - ps.tcp(home)).max())
    what = "the symbolic model" if family else "the kinematic model"
    results.append(CheckResult(f"twin TCP matches {what}", tcp_err < 1e-6, f"max |difference| {tcp_err:.2e} m at home"))
    rng = np.random.default_rng(seed)
    Q = rng.uniform(ps.lower, ps.upper, size=(samples, ps.nq))
    collides, tcp = twin.check_batch(Q)
    model_err = float(np.abs(tcp - ps.model().tcp(Q)).max())
    results.append(CheckResult("twin TCP matches the model at random states", model_err < 1e-5,
                               f"max |difference| {model_err:.2e} m over {samples} states"))
    frac = float(collides.mean())
    # a family's twin must show both (a collision model that never or always collides is broken);
    # an arm from a URDF may well never collide with itself in an empty scene
    ok = 0.0 < frac < 1.0 if family else frac < 1.0
    results.append(CheckResult("random states: some free, some colliding" if family else "random states: some free",
                               ok, f"{100 * frac:.1f} % of {samples} random states collide"))
    twin.set_q(home)
    return results
