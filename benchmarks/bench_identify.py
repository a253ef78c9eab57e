"""Identification cost against the number of measured poses: time and peak memory stay linear.

Each size runs in a fresh process (peak RSS is per process) and fits ``hebi-rrr``'s lengths
from N simulated poses with 1 mm noise. Figures are printed as ratios against the smallest
size measured in the same run: with linear cost, time and memory above the interpreter's
baseline grow like N (the old ``svd(full_matrices=True)`` grew like N^2: 6000 rows took 5 GB).

Run: ``python benchmarks/bench_identify.py`` (``--sizes 10000 100000 1000000``,
``--method lstsq|nonlinear|per-point``).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys

_CHILD = r"""
import json, resource, sys, time
import numpy as np
from armtwin.identify import identify
from armtwin.urdf import load_robot

n, method = int(sys.argv[1]), sys.argv[2]
ps = load_robot("hebi-rrr")
rng = np.random.default_rng(0)
q = rng.uniform(ps.lower, ps.upper, (n, 3))
if method == "per-point":       # the paper's method refuses poses whose 3x3 system is singular
    from armtwin.identify.perpoint import SINGULAR_LIMIT, per_point_condition
    q = q[per_point_condition(ps.family, q) < SINGULAR_LIMIT]
tcp = ps.tcp(q) + rng.normal(0.0, 1e-3, (len(q), 3))
zero_x = float(ps.tcp(np.zeros(3))[0])
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
res = identify(ps.family, q, tcp, zero_x=zero_x, method=method, nominal=ps.lengths, limits=(ps.lower, ps.upper))
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
err = max(abs(res.parameters[k] - ps.lengths[k]) for k in ps.lengths)
print(json.dumps({"n": n, "seconds": dt, "peak_mb": peak / 1024, "start_mb": before / 1024, "max_error_m": err}))
"""


def run(n: int, method: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, str(n), method], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench_identify: {method} at {n:,} poses failed: {out.stderr.strip().splitlines()[-1]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--method", default="lstsq", choices=("lstsq", "nonlinear", "per-point"))
    a = ap.parse_args()
    rows = [run(n, a.method) for n in a.sizes]
    base = rows[0]
    base_extra = max(base["peak_mb"] - base["start_mb"], 1e-3)
    print(f"identify --method {a.method}, hebi-rrr, 1 mm noise; ratios against N = {base['n']:,} (same run)")
    print(f"{'poses':>10} {'seconds':>9} {'x time':>8} {'peak MB':>9} {'extra MB':>9} {'x extra':>8} "
          f"{'x poses':>8} {'max err m':>10}")
    for r in rows:
        extra = r["peak_mb"] - r["start_mb"]
        print(f"{r['n']:>10,} {r['seconds']:>9.2f} {r['seconds'] / base['seconds']:>8.1f} {r['peak_mb']:>9.0f} "
              f"{extra:>9.0f} {extra / base_extra:>8.1f} {r['n'] / base['n']:>8.0f} {r['max_error_m']:>10.2e}")


if __name__ == "__main__":
    main()
