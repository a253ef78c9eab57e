"""Import cost of each part and of ``armtwin --help``, against a bare interpreter (same run).

Run: python benchmarks/bench_import.py [--repeat 5]

Prints the median wall time of a fresh ``python -c 'import X'`` per part, its cost over
``python -c pass``, and which heavy libraries the import loaded. Target: ``armtwin --help`` within
0.3 s on this 2-core machine; it must not import PyBullet, sympy or scipy, and ``import
armtwin.identify`` none of them nor yourdfpy (tests/test_layout.py checks both).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

#: libraries whose import costs a second or more here (yourdfpy pulls trimesh and lxml)
HEAVY = ("pybullet", "sympy", "scipy", "yourdfpy", "trimesh", "gymnasium", "torch", "viser", "hebi", "dask")
PARTS = ["armtwin", "armtwin.urdf", "armtwin.twin.scene", "armtwin.twin", "armtwin.rl", "armtwin.rl.table",
         "armtwin.identify", "armtwin.bridge", "armtwin.workflows.correction", "armtwin.view", "armtwin.cli"]


def wall(argv, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def heavy_loaded(part: str) -> str:
    code = f"import sys, {part}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return out.stdout.strip() or "-"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    base = wall([sys.executable, "-c", "pass"], args.repeat)
    print(f"{'what':32s}{'wall [s]':>10s}{'over bare python':>18s}  heavy libraries loaded")
    print(f"{'python -c pass (baseline)':32s}{base:10.3f}{'':>18s}")
    for part in PARTS:
        t = wall([sys.executable, "-c", f"import {part}"], args.repeat)
        print(f"{'import ' + part:32s}{t:10.3f}{t - base:15.3f} s  {heavy_loaded(part)}")
    t = wall([sys.executable, "-m", "armtwin", "--help"], args.repeat)
    print(f"{'armtwin --help':32s}{t:10.3f}{t - base:15.3f} s   ({t / base:.1f}x bare python; target <= 0.3 s)")


if __name__ == "__main__":
    main()
