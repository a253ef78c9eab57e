"""What solid meshes cost: the inside test against trimesh's, and the twin's checks with them.

- ``inside``: points per second of :class:`armtwin.twin.solid.SolidMesh` (ray parity over a
  footprint grid, numpy) against trimesh's own ``contains`` (ray tests through embree or rtree,
  the baseline of this run) on closed meshes of growing size; their verdicts must agree except
  within 1e-6 m of the surface.
- ``twin``: microseconds per state of ``Twin.check_batch`` for each robot in a scene with a
  closed mesh block, against the same block as a PyBullet box primitive (the baseline) and
  against the mesh seen as a surface only (PyBullet's queries alone, what the twin did before
  closed meshes were solids), and a 14-bin table fill of the mesh scene against the box scene.

    python benchmarks/bench_solids.py --quick
    python benchmarks/bench_solids.py
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from armtwin.twin.solid import SolidMesh


def bench_inside(quick: bool) -> None:
    rng = np.random.default_rng(0)
    n = 20_000 if quick else 200_000
    print(f"inside test, {n} random points in the box around each mesh")
    print(f"{'mesh':>22s} {'faces':>7s} {'armtwin pts/s':>14s} {'trimesh pts/s':>14s} {'ratio':>6s} {'differ':>6s}")
    meshes = [("box", trimesh.creation.box(extents=(0.3, 0.3, 0.3))),
              ("torus", trimesh.creation.torus(0.3, 0.1)),
              ("icosphere(4)", trimesh.creation.icosphere(4, 0.5)),
              ("icosphere(6)", trimesh.creation.icosphere(6, 0.5))]
    for name, mesh in meshes:
        solid = SolidMesh(mesh.vertices, mesh.faces)
        lo, hi = mesh.bounds
        P = rng.uniform(lo - 0.05, hi + 0.05, size=(n, 3))
        t0 = time.perf_counter()
        mine = solid.contains(P)
        t1 = time.perf_counter()
        theirs = mesh.contains(P)
        t2 = time.perf_counter()
        differ = np.flatnonzero(mine != theirs)
        if len(differ):
            assert np.abs(trimesh.proximity.signed_distance(mesh, P[differ])).max() < 1e-6
        print(f"{name:>22s} {len(mesh.faces):7d} {n / (t1 - t0):14.0f} {n / (t2 - t1):14.0f} "
              f"{(t2 - t1) / (t1 - t0):6.2f} {len(differ):6d}")


def bench_twin(quick: bool) -> None:
    from armtwin.rl import Grid
    from armtwin.rl.table import build_table
    from armtwin.twin import Twin, load_scene
    from armtwin.urdf import load_robot

    places = {"hebi-rrr": ([0.28, 0.0, 0.10], 0.22), "makeblock-rrp": ([0.17, 0.0, 0.0], 0.10)}
    n = 2000 if quick else 20000
    bins = 10 if quick else 14
    print(f"\ntwin checks: check_batch of {n} random states, a table of {bins}^3 states")
    print(f"{'robot':>14s} {'mesh us/state':>14s} {'surface only':>13s} {'box us/state':>13s} {'ratio':>6s} "
          f"{'mesh fill s':>12s} {'box fill s':>11s} {'ratio':>6s}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for robot, (pos, size) in places.items():
            ps = load_robot(robot)
            trimesh.creation.box(extents=(size, size, size)).export(folder / "block.stl")
            (folder / "mesh.toml").write_text(f'[ground]\nz = -0.2\n[[obstacle]]\nname = "block"\nshape = "mesh"\n'
                                              f'file = "block.stl"\nposition = {pos}\n')
            (folder / "box.toml").write_text(f'[ground]\nz = -0.2\n[[obstacle]]\nname = "block"\nshape = "box"\n'
                                             f"size = {[size] * 3}\nposition = {pos}\n")
            Q = np.random.default_rng(1).uniform(ps.lower, ps.upper, size=(n, 3))
            row = []
            for kind in ("mesh", "box"):
                with Twin(ps, load_scene(str(folder / f"{kind}.toml"))) as twin:
                    t0 = time.perf_counter()
                    twin.check_batch(Q)
                    t1 = time.perf_counter()
                    build_table(twin, Grid.for_robot(ps, (bins,) * 3), cache_dir=False, workers=1)
                    t2 = time.perf_counter()
                    surface = np.nan
                    if twin.solids:             # the same checks with the mesh as a surface
                        solids, twin.solids = twin.solids, {}
                        t3 = time.perf_counter()
                        twin.check_batch(Q)
                        surface = (time.perf_counter() - t3) / n * 1e6
                        twin.solids = solids
                row.append(((t1 - t0) / n * 1e6, surface, t2 - t1))
            (cm, sm, fm), (cb, _, fb) = row
            print(f"{robot:>14s} {cm:14.1f} {sm:13.1f} {cb:13.1f} {cm / cb:6.2f} {fm:12.2f} {fb:11.2f} {fm / fb:6.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer points and states")
    args = ap.parse_args()
    bench_inside(args.quick)
    bench_twin(args.quick)


if __name__ == "__main__":
    main()
