"""How close ``pick-place --correct`` grasps and releases, over seeds: the twin corrects itself
while the task runs.

For each robot the true arm differs from the twin (``--true-set``, the task and the error of
``tests/test_cli_correct.py``: l3 1 cm longer for hebi-rrr, 0.8 cm for makeblock-rrp) and the
simulated arm's noise is seeded (``--seed s``, s = 0 .. ``--seeds`` - 1). Every seed runs the task
twice in this process, as ``armtwin pick-place ROBOT ... --backend sim --fast --json`` does: with
``--correct`` and, as the baseline measured in the same run, without it (the wrong twin's plans).
Printed per robot: the runs whose task succeeded (the simulated gripper grasped the object and
released it at the place), the grasp and release errors (median / maximum, mm) of both, the ratio of the worst corrected error to the worst uncorrected one, and the twins
swapped in and motions planned or aimed again per run.

Run: ``python benchmarks/bench_pick_place_correct.py`` (20 seeds per robot, about 8 minutes on 2
cores); ``--seeds 3`` for a quick look; ``--json FILE`` writes every run.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile

import numpy as np

ROBOTS = ("hebi-rrr", "makeblock-rrp")
TRUE_SET = {"hebi-rrr": "l3=0.27", "makeblock-rrp": "l3=0.08"}
TASK = {"hebi-rrr": ("0.3 -0.1 0.1", "0.15 0.3 0.15"), "makeblock-rrp": ("0.17 0.05 -0.09", "0.08 0.12 -0.07")}


def run_one(robot: str, seed: int, correct: bool, bins: int) -> dict:
    """One task run, quiet; its report (``ok``, ``pick_error_m``, ``place_error_m``, ...)."""
    from armtwin.cli import main

    pick, place = (v.split() for v in TASK[robot])
    with tempfile.TemporaryDirectory(prefix="armtwin-bench-") as folder:
        argv = ["pick-place", robot, "--pick", *pick, "--place", *place, "--bins", str(bins), "--backend", "sim",
                "--fast", "--true-set", TRUE_SET[robot], "--seed", str(seed), "--json"]
        if correct:
            argv += ["--correct", "--correct-dir", folder]
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    if code not in (0, 1) or not out.getvalue().strip():    # 1: the task ran, the grasp or release failed
        return {"robot": robot, "seed": seed, "correct": correct, "ran": False, "ok": False,
                "error": err.getvalue().strip()[-300:]}
    rep = json.loads(out.getvalue())
    swaps = rep["correction"]["swaps"] if correct else []
    return {"robot": robot, "seed": seed, "correct": correct, "ran": True, "ok": bool(rep["ok"]),
            "pick_error_m": rep["pick_error_m"], "place_error_m": rep["place_error_m"], "swaps": len(swaps),
            "replans": sum(g["replans"] for g in rep.get("goals", []))}


def _mm(values) -> str:
    v = 1000 * np.asarray(values, dtype=float)
    return f"{np.median(v):5.2f} / {v.max():5.2f}" if len(v) else "    - /     -"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--robot", choices=ROBOTS, action="append", help="default: both")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--bins", type=int, default=16)
    ap.add_argument("--json", metavar="FILE")
    a = ap.parse_args(argv)
    runs = []
    print(f"{'robot':14} {'mode':10} {'task ok':>7}  {'grasp mm (med/max)':>19}  {'release mm':>13}  swaps  replans")
    for robot in a.robot or ROBOTS:
        worst = {}
        for correct in (False, True):
            rs = [run_one(robot, s, correct, a.bins) for s in range(a.seeds)]
            runs += rs
            ran = [r for r in rs if r["ran"]]
            mode = "--correct" if correct else "wrong twin"
            worst[correct] = max((max(r["pick_error_m"], r["place_error_m"]) for r in ran), default=float("nan"))
            swaps = f"{np.mean([r['swaps'] for r in ran]):5.1f}" if ran and correct else "    -"
            replans = f"{np.mean([r['replans'] for r in ran]):7.1f}" if ran and correct else "      -"
            ok = sum(r["ok"] for r in rs)
            print(f"{robot:14} {mode:10} {ok:>4}/{len(rs):<2}  {_mm([r['pick_error_m'] for r in ran]):>19}  "
                  f"{_mm([r['place_error_m'] for r in ran]):>13}  {swaps}  {replans}", flush=True)
            for r in rs:
                if not r["ran"]:
                    print(f"  seed {r['seed']} did not run: {r['error']}")
        print(f"{robot:14} worst error corrected / wrong twin: {worst[True] / worst[False]:.3f}")
    if a.json:
        from armtwin.io import atomic_write

        atomic_write(a.json, json.dumps(runs, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
