"""Pick-and-place over random pick/place pairs: how often the task plans (and runs on the
simulated arm) when both points have a free IK branch with a free vertical approach.

For each robot (default both built-ins, default scene and options) ``--pairs`` pairs are drawn
from a seeded generator: a pick point is the TCP of a uniformly random collision-free joint
state, a place point the same with the held sphere at the TCP. A pair is **eligible** when each
point has an IK branch (:func:`armtwin.rl.ik.approach_lines`, every seed) whose whole vertical
line — at the default approach height, or at half or a quarter of it, as pick-place shortens it —
is free in the twin in the task's held states, checked by sampling (the twin's ``in_collision``
every ``--dense`` m of TCP travel; an independent check, not the planner's clearance proof).
Printed per robot: how many pairs plan, of all and of the eligible ones (the goal: every
eligible pair), and how many ineligible pairs planned (a plan where the sampled check finds no free
approach would be a proof the sampling contradicts: expected 0).

Every pair is planned with :func:`armtwin.rl.pickplace.plan_pick_place` (this tree)
and with the same function of ``--baseline`` (a git revision, default ``main``; extracted with
``git archive`` into a temporary folder and run in a subprocess of its own on the same pairs),
both on the same cached tables. ``--execute K`` also runs the first K of this tree's plans on the
sim backend (virtual clock, the simulated gripper) through the safety layer, as ``pick-place
--backend sim --fast`` does, and counts the grasps.

**train**: ``--goals`` random goals reachable freely (TCPs of random free joint states that
:func:`armtwin.rl.targets.check_target` accepts), each trained at every ``--train-bins`` (default 24,
the default, and 10) and run from home (``armtwin train`` then ``armtwin run --json``, in process),
with this tree and the baseline: how many reach the goal, and the worst final TCP error.

Run: ``python benchmarks/bench_pickplace.py`` (``--pairs 50``; ``--quick``: 10 pairs, 5 goals, no
baseline; ``--json FILE`` writes the figures).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROBOTS = ("hebi-rrr", "makeblock-rrp")
_HERE = os.path.dirname(os.path.abspath(__file__))


def _line_free(twin, q_line: np.ndarray, held_radius, dense: float) -> bool:
    """The joint line (M, n) free in ``twin`` at every sample, interpolated so that the TCP moves
    at most about ``dense`` m between checks."""
    twin.set_held(held_radius)
    try:
        ps = twin.params
        for a, b in zip(q_line[:-1], q_line[1:]):
            d = float(np.linalg.norm(ps.tcp(b) - ps.tcp(a)))
            n = max(2, int(np.ceil(d / dense)) + 1)
            for t in np.linspace(0.0, 1.0, n):
                if twin.in_collision(a + t * (b - a)):
                    return False
        return not twin.in_collision(q_line[-1])
    finally:
        twin.set_held(None)


def has_free_approach(twin, point, held_down, held_up, approach: float, dense: float) -> bool:
    from armtwin.rl.ik import approach_lines

    ps = twin.params
    for frac in (1.0, 0.5, 0.25):
        for line in approach_lines(ps.model(), point, approach * frac, home=ps.home, n_seeds=48):
            if _line_free(twin, line.q, held_down, dense) and _line_free(twin, line.q, held_up, dense):
                return True
    return False


def draw_pairs(ps, scene, n_pairs: int, seed: int, approach: float, dense: float) -> tuple[list, list]:
    """``(pairs, eligible)``: ``n_pairs`` reachable (pick, place) pairs and whether each is eligible."""
    from armtwin.errors import ArmtwinError
    from armtwin.rl.targets import check_task_points
    from armtwin.twin import Twin

    rng = np.random.default_rng(seed)
    held = ps.family.task_held_radius
    pairs, eligible = [], []
    with Twin(ps, scene) as twin:
        def point(radius):
            while True:
                q = rng.uniform(ps.lower, ps.upper)
                twin.set_held(radius)
                try:
                    if not twin.in_collision(q):
                        return np.asarray(twin.tcp(q), dtype=float).round(4)
                finally:
                    twin.set_held(None)

        while len(pairs) < n_pairs:
            pick, place = point(None), point(held)
            try:
                check_task_points(twin, pick, place, held)
            except ArmtwinError:
                continue
            pairs.append((pick.tolist(), place.tolist()))
            eligible.append(has_free_approach(twin, pick, None, held, approach, dense)
                            and has_free_approach(twin, place, held, None, approach, dense))
    return pairs, eligible


TRAIN_WORKER = r"""
import contextlib, io, json, os, sys, tempfile
from armtwin.cli import main
job = json.load(sys.stdin)
out, path = [], os.path.join(tempfile.mkdtemp(), "p.npz")
for goal in job["goals"]:
    row = {}
    for bins in job["bins"]:
        so, se = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            rc = main(["train", job["robot"], "--goal", *map(str, goal), "--bins", str(bins), "-o", path, "--force"])
        if rc != 0:
            row[str(bins)] = {"ok": False, "why": se.getvalue().strip()}
            continue
        so = io.StringIO()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(io.StringIO()):
            rc = main(["run", path, "--json"])
        r = json.loads(so.getvalue())
        row[str(bins)] = {"ok": rc == 0, "why": "" if rc == 0 else "run did not reach the goal", "error_m": r["distance"]}
    out.append(row)
json.dump(out, sys.stdout)
"""

WORKER = r"""
import json, sys, time
import numpy as np
from armtwin.errors import ArmtwinError
from armtwin.rl.pickplace import plan_pick_place
from armtwin.twin import Twin
from armtwin.urdf import load_robot
job = json.load(sys.stdin)
ps = load_robot(job["robot"])
out = []
with Twin(ps, "default") as twin:
    for pick, place in job["pairs"]:
        t0 = time.perf_counter()
        try:
            plan = plan_pick_place(twin, pick, place)
            ok, why = True, ""
        except ArmtwinError as exc:
            ok, why = False, str(exc)
        out.append({"ok": ok, "why": why, "seconds": time.perf_counter() - t0})
json.dump(out, sys.stdout)
"""


def plan_pairs(robot: str, pairs: list, pythonpath: str) -> list[dict]:
    """Plan every pair with the tree at ``pythonpath``, in a process of its own."""
    return _worker(WORKER, {"robot": robot, "pairs": pairs}, pythonpath)


def train_goals(robot: str, goals: list, bins: list, pythonpath: str) -> list[dict]:
    """``train`` then ``run`` (from home) each goal at each of ``bins`` with the tree at ``pythonpath``."""
    return _worker(TRAIN_WORKER, {"robot": robot, "goals": goals, "bins": bins}, pythonpath)


def draw_goals(ps, scene, n: int, seed: int) -> list:
    """``n`` goals reachable freely: TCPs of random free joint states that :func:`check_target` accepts."""
    from armtwin.rl.targets import target_reach
    from armtwin.twin import Twin

    rng = np.random.default_rng(seed)
    goals = []
    with Twin(ps, scene) as twin:
        while len(goals) < n:
            q = rng.uniform(ps.lower, ps.upper)
            if twin.in_collision(q):
                continue
            g = np.asarray(twin.tcp(q), dtype=float).round(4)
            if target_reach(twin, g, "goal").q is not None:
                goals.append(g.tolist())
    return goals


def _worker(code: str, job: dict, pythonpath: str) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=pythonpath)
    proc = subprocess.run([sys.executable, "-c", code], input=json.dumps(job),
                          capture_output=True, text=True, env=env, check=False, cwd=pythonpath)  # -c: cwd first
    if proc.returncode != 0:
        raise SystemExit(f"the planner at {pythonpath} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout)


def execute(robot: str, pairs: list) -> list[bool]:
    """Plan and run each pair on the sim backend (virtual clock, simulated gripper): grasped?"""
    from armtwin.bridge import SafeArm, open_backend, open_gripper
    from armtwin.rl.pickplace import plan_pick_place
    from armtwin.twin import Twin
    from armtwin.urdf import load_robot
    from armtwin.workflows.pick_place import run_task, split_at_events
    from armtwin.workflows.travel import settle_tolerance

    ps = load_robot(robot)
    out = []
    with Twin(ps, "default") as twin:
        for pick, place in pairs:
            plan = plan_pick_place(twin, pick, place)
            backend = open_backend("sim", ps, true_ps=ps, scene=twin.scene, realtime=False)
            with Twin(ps, twin.scene) as safety, backend:
                gripper = open_gripper(backend, objects=[plan.pick])
                gripper.connect()
                try:
                    r = run_task(SafeArm(backend, safety), gripper, split_at_events(plan.path_q(), plan.gripper_events()),
                                 held_radius=plan.held_radius, pick=plan.pick, place=plan.place,
                                 measure_tcp=backend.true_tcp, settle_tol=settle_tolerance(ps, 0.0005))
                finally:
                    gripper.close()
            out.append(bool(r["ok"]) and r["pick_error_m"] < 0.002 and r["place_error_m"] < 0.002)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--robot", choices=ROBOTS, action="append", help="default: both")
    ap.add_argument("--pairs", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dense", type=float, default=0.001, help="m of TCP travel between the eligibility checks")
    ap.add_argument("--baseline", default="main", help="git revision planned on the same pairs ('' : none)")
    ap.add_argument("--execute", type=int, default=5, metavar="K", help="run the first K pairs on the sim backend")
    ap.add_argument("--goals", type=int, default=30, help="random reachable goals for train (at each --train-bins)")
    ap.add_argument("--train-bins", type=int, nargs="+", default=[24, 10])
    ap.add_argument("--quick", action="store_true", help="10 pairs, 5 goals, no baseline, 2 executed")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    if args.quick:
        args.pairs, args.goals, args.baseline, args.execute = 10, 5, "", 2
    from armtwin.rl.pickplace import APPROACH_M
    from armtwin.urdf import load_robot

    root = os.path.dirname(_HERE)
    base_dir = None
    if args.baseline:
        base_dir = tempfile.mkdtemp(prefix="armtwin-base-")
        archive = subprocess.run(["git", "-C", root, "archive", args.baseline], capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", base_dir], input=archive, check=True)
    figures = {}
    for robot in args.robot or ROBOTS:
        ps = load_robot(robot)
        t0 = time.perf_counter()
        pairs, eligible = draw_pairs(ps, "default", args.pairs, args.seed, APPROACH_M, args.dense)
        drawn = time.perf_counter() - t0
        el = np.array(eligible, dtype=bool)
        now = plan_pairs(robot, pairs, root)
        base = plan_pairs(robot, pairs, base_dir) if base_dir else None
        ran = execute(robot, [p for p, r in zip(pairs, now) if r["ok"]][:args.execute]) if args.execute else []
        ok = np.array([r["ok"] for r in now], dtype=bool)
        fig = {"pairs": len(pairs), "eligible": int(el.sum()), "planned": int(ok.sum()),
               "planned_eligible": int((ok & el).sum()), "planned_ineligible": int((ok & ~el).sum()),
               "eligible_rate": float((ok & el).sum() / max(1, el.sum())),
               "median_plan_s": float(np.median([r["seconds"] for r in now])),
               "failures": [{"pick": p[0], "place": p[1], "eligible": bool(e), "why": r["why"]}
                            for p, e, r in zip(pairs, eligible, now) if not r["ok"]],
               "executed": len(ran), "grasped_and_placed": int(sum(ran)), "draw_seconds": round(drawn, 1)}
        line = (f"{robot}: {int(ok.sum())}/{len(pairs)} reachable pairs plan; {fig['planned_eligible']}/{int(el.sum())} "
                f"of the eligible ones ({100 * fig['eligible_rate']:.0f} %), {fig['planned_ineligible']} ineligible ones; "
                f"median {fig['median_plan_s']:.2f} s per task")
        if base is not None:
            bok = np.array([r["ok"] for r in base], dtype=bool)
            fig.update(baseline=args.baseline, baseline_planned=int(bok.sum()),
                       baseline_planned_eligible=int((bok & el).sum()),
                       baseline_median_plan_s=float(np.median([r["seconds"] for r in base])))
            line += (f"\n  baseline {args.baseline}: {int(bok.sum())}/{len(pairs)} reachable pairs, "
                     f"{fig['baseline_planned_eligible']}/{int(el.sum())} eligible, median "
                     f"{fig['baseline_median_plan_s']:.2f} s per task")
        if ran:
            line += f"\n  on the sim arm: {sum(ran)}/{len(ran)} grasped and placed within 2 mm"
        if args.goals:
            goals = draw_goals(ps, "default", args.goals, args.seed)
            trained = train_goals(robot, goals, args.train_bins, root)
            btrained = train_goals(robot, goals, args.train_bins, base_dir) if base_dir else None
            for b in args.train_bins:
                k = str(b)
                got = sum(r[k]["ok"] for r in trained)
                fig[f"train_bins_{b}"] = {"goals": len(goals), "reached": got,
                                          "worst_error_m": max((r[k].get("error_m", 0.0) for r in trained if r[k]["ok"]),
                                                               default=None),
                                          "failures": [{"goal": g, "why": r[k]["why"]} for g, r in zip(goals, trained)
                                                       if not r[k]["ok"]]}
                line += (f"\n  train --bins {b}: {got}/{len(goals)} reachable goals reached from home, worst TCP error "
                         f"{1000 * (fig[f'train_bins_{b}']['worst_error_m'] or 0.0):.2g} mm")
                if btrained is not None:
                    bgot = sum(r[k]["ok"] for r in btrained)
                    fig[f"train_bins_{b}"].update(baseline_reached=bgot, baseline_worst_error_m=max(
                        (r[k].get("error_m", 0.0) for r in btrained if r[k]["ok"]), default=None))
                    line += (f"; baseline {bgot}/{len(goals)}, worst "
                             f"{1000 * (fig[f'train_bins_{b}']['baseline_worst_error_m'] or 0.0):.2g} mm")
        figures[robot] = fig
        print(line, flush=True)
        for f in fig["failures"]:
            print(f"  failed ({'eligible' if f['eligible'] else 'ineligible'}): --pick {' '.join(map(str, f['pick']))} "
                  f"--place {' '.join(map(str, f['place']))}: {f['why'][:160]}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(figures, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
