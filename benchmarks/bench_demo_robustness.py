"""How robust the correction loop is: ``armtwin demo`` over seeded random twin errors.

For each robot and error range, every length of the initial twin is off by a uniform random
amount in the range with a random sign, within the plausible range of a length read off a drawing
(:func:`armtwin.workflows.correction.random_twin_set`; seed ``s`` draws the set and seeds the
simulated arm's noise), and the whole loop runs in this process as ``armtwin demo --noise 0.0005
--seed s`` does (the family's grid and targets, no table cache: the fills are timed). Reported per
robot and range: runs, successes, failures (a refusal of the fill engine's collision-margin check,
issue 19 item 1, counted apart, with its seeds), the worst TCP error of a run before and after
correction (median and maximum over the runs), how many runs went to a substitute point for a
target the wrong twin could not reach and how many started with pairs unchecked, and the wall
time per run as a ratio to the family's default demo (its built-in twin error), measured in the
same run.

Run: ``python benchmarks/bench_demo_robustness.py`` (10 seeds at 1-4 cm and 8 at 0.5-2 cm per
robot, as issue 19 tried; about 6 minutes on 2 cores). ``--quick``: 2 seeds per range on small
grids. ``--json FILE`` writes every run.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import time

import numpy as np

RANGES = {"1-4 cm": (0.01, 0.04), "0.5-2 cm": (0.005, 0.02)}
ROBOTS = ("hebi-rrr", "makeblock-rrp")
NOISE = 0.0005
QUICK_BINS = {"hebi-rrr": (25, 19, 25), "makeblock-rrp": (25, 25, 11)}
MARGIN = "rounds a cylinder's corners differently"


def run_one(robot: str, twin_set: list[str], seed: int, bins) -> dict:
    """One demo run, quiet; its outcome as a dict (``ok``, errors, seconds, the error text)."""
    from armtwin.errors import ArmtwinError
    from armtwin.workflows.correction import demo_setup, run_demo

    import tempfile

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="armtwin-bench-") as out:
        try:
            true_ps, twin_ps, targets, b = demo_setup(robot, twin_set=twin_set, bins=bins)
            with contextlib.redirect_stderr(io.StringIO()):
                r = run_demo(true_ps, twin_ps, "default", targets, b, out=out, tolerance=None, poses=12, noise=NOISE,
                             feedback_noise=0.0005, planner="shortest", seed=seed, cache_dir=False)
        except ArmtwinError as exc:
            return {"robot": robot, "seed": seed, "twin_set": twin_set, "ok": False, "error": str(exc),
                    "seconds": time.perf_counter() - t0}
    return {"robot": robot, "seed": seed, "twin_set": twin_set, "ok": True, "seconds": time.perf_counter() - t0,
            "before_m": max(r["tcp_error_before_m"]), "after_m": max(r["tcp_error_after_m"]),
            "substitutes": len(r["substitutes_before"]), "unchecked": r["unchecked_before"]}


def _mm(values) -> str:
    v = 1000 * np.asarray(values, dtype=float)
    return f"{np.median(v):6.1f} / {v.max():6.1f}" if len(v) else "     - /      -"


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--wide", type=int, default=10, help="seeds per robot at 1-4 cm (default 10)")
    ap.add_argument("--mild", type=int, default=8, help="seeds per robot at 0.5-2 cm (default 8)")
    ap.add_argument("--robot", action="append", choices=ROBOTS, help="one robot (repeatable; default both)")
    ap.add_argument("--quick", action="store_true", help="2 seeds per range, small grids")
    ap.add_argument("--json", metavar="FILE", help="write every run as JSON")
    a = ap.parse_args()
    if a.quick:
        a.wide = a.mild = 2
    from armtwin.urdf import load_robot
    from armtwin.workflows.correction import random_twin_set

    runs: list[dict] = []
    print(f"armtwin demo --noise {NOISE} over seeded random twin errors (every length off by the range, random "
          f"sign){' on small grids' if a.quick else ''}; time per run against the family's default demo\n")
    print(f"{'robot':15s}{'errors':10s}{'runs':>5s}{'ok':>4s}{'margin':>7s}{'other':>6s}"
          f"{'before median/max mm':>22s}{'after median/max mm':>21s}{'subst.':>7s}{'unchk.':>7s}"
          f"{'s/run':>7s}{'x default':>10s}")
    for robot in a.robot or ROBOTS:
        ps = load_robot(robot)
        bins = QUICK_BINS[robot] if a.quick else None
        run_one(robot, [], 0, QUICK_BINS[robot])      # warm-up: imports and first calls are not timed
        base = run_one(robot, [], 0, bins)            # the family's default demo: the baseline
        if not base["ok"]:
            raise SystemExit(f"the default demo of {robot} fails: {base['error']}")
        for label, (lo, hi) in RANGES.items():
            n = a.wide if label == "1-4 cm" else a.mild
            rows = []
            for seed in range(n):
                twin_set = random_twin_set(ps, np.random.default_rng(seed), lo, hi)
                row = run_one(robot, twin_set, seed, bins)
                row["range"] = label
                rows.append(row)
            runs += rows
            ok = [r for r in rows if r["ok"]]
            margin = [r for r in rows if not r["ok"] and MARGIN in r["error"]]
            other = [r for r in rows if not r["ok"] and MARGIN not in r["error"]]
            sec = float(np.median([r["seconds"] for r in ok])) if ok else float("nan")
            print(f"{robot:15s}{label:10s}{len(rows):5d}{len(ok):4d}{len(margin):7d}{len(other):6d}"
                  f"{_mm([r['before_m'] for r in ok]):>22s}{_mm([r['after_m'] for r in ok]):>21s}"
                  f"{sum(r['substitutes'] > 0 for r in ok):7d}{sum(bool(r['unchecked']) for r in ok):7d}"
                  f"{sec:7.1f}{sec / base['seconds']:10.2f}")
            if margin:
                print(f"    refused by the fill engine's margin check (issue 19 item 1): seeds "
                      f"{', '.join(str(r['seed']) for r in margin)}")
            for r in other:
                print(f"    seed {r['seed']} {r['twin_set']}: {r['error']}")
        print(f"    default demo of {robot}: {base['seconds']:.1f} s, worst error {1000 * base['before_m']:.1f} -> "
              f"{1000 * base['after_m']:.1f} mm")
    done = [r for r in runs if r["ok"]]
    counted = [r for r in runs if r["ok"] or MARGIN not in r.get("error", "")]
    if done:
        print(f"\n{len(done)} of {len(counted)} runs the loop could start succeeded "
              f"({len(runs) - len(counted)} refused by the fill engine); worst error after correction "
              f"{1000 * max(r['after_m'] for r in done):.2f} mm (measurement noise {1000 * NOISE:.1f} mm)")
    if a.json:
        from armtwin.io import atomic_write

        atomic_write(a.json, json.dumps(runs, indent=2) + "\n")


if __name__ == "__main__":
    main()
