"""What a table fill costs against what armtwin estimates before the fill (``check_fill_cost``).

For a set of grids of both built-in arms in their default scenes (coarse joints: long moves and
many motion samples; fine grids: few), fill the table in this process and print the measured peak
memory (tracemalloc) and time beside the estimate, and their ratio. An estimate is meant as an
upper bound of memory (ratio >= 1) that stays within an order of magnitude on grids people use.

    python benchmarks/bench_fill_cost.py            # about a minute on 2 cores
    python benchmarks/bench_fill_cost.py --quick    # three grids
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

GRIDS = [("hebi-rrr", (24, 24, 24)), ("hebi-rrr", (64, 64, 64)), ("hebi-rrr", (10, 10, 100)),
         ("hebi-rrr", (6, 6, 60)), ("hebi-rrr", (2, 2, 250)), ("makeblock-rrp", (24, 24, 24)),
         ("makeblock-rrp", (40, 40, 10)), ("makeblock-rrp", (2, 120, 2)), ("makeblock-rrp", (3, 3, 200))]
QUICK = [GRIDS[0], GRIDS[3], GRIDS[7]]


def main() -> None:
    a = argparse.ArgumentParser(description="What a table fill costs against armtwin's estimate.")
    a.add_argument("--quick", action="store_true", help="three grids only")
    args = a.parse_args()
    from armtwin.rl import Grid, build_table
    from armtwin.rl.grid import fill_cost
    from armtwin.twin import Twin
    from armtwin.urdf import load_robot

    print(f"{'robot':14s} {'bins':>14s} {'states':>8s} {'samples/state':>18s} {'est MB':>8s} {'peak MB':>8s} "
          f"{'est/peak':>8s} {'est s':>7s} {'fill s':>7s}")
    for robot, bins in QUICK if args.quick else GRIDS:
        ps = load_robot(robot)
        with Twin(ps, "default") as twin:
            grid = Grid.for_robot(ps, bins)
            est = fill_cost(ps, grid, len(twin.scene.obstacles))
            tracemalloc.start()
            t0 = time.perf_counter()
            build_table(twin, grid, cache_dir=False, progress=False, workers=1)
            took = time.perf_counter() - t0
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        samples = " ".join(f"{v:.1f}" for v in est["samples"])
        print(f"{robot:14s} {'x'.join(map(str, bins)):>14s} {grid.n_states:8d} {samples:>18s} "
              f"{est['bytes'] / 1e6:8.1f} {peak / 1e6:8.1f} {est['bytes'] / peak:8.1f} {est['seconds']:7.1f} "
              f"{took:7.1f}")


if __name__ == "__main__":
    main()
