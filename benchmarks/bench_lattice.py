"""The lattice search against OMPL's RRT-Connect on a 6-7 joint URDF arm, same collision function,
same run; and against the table planner on hebi-rrr.

**URDF arm** (default pybullet_data's KUKA iiwa, 7 joints; ``--arm xarm`` for the xArm6): a
scene with a box (0.2 x 0.6 x 0.5 m) between the home pose (the zero state, upright) and the
goals. Each of ``--goals`` goals is a TCP point of a random collision-free joint state behind the
box (x > 0.6 m) that the straight joint segment from home does not reach; its collision-free IK
branches (:func:`armtwin.rl.ik.ik_branches`) are the goal states of both planners. Both get the
same collision function (``ModelCollision.collides``: the arm at q against the box, the ground and
itself, in PyBullet) and check a straight motion by sampling it at most ``--resolution`` rad
apart (OMPL: its state validity checking resolution set to the same length):

- lattice: :func:`armtwin.rl.lattice.plan_lattice` on ``--bins`` per joint, ``--epsilon``, the
  joint-distance heuristic to the nearest goal state (``--heuristic both``: the larger of it and
  the voxel-BFS workspace heuristic; ``workspace``: that alone), then
  :func:`~armtwin.rl.lattice.shortcut`; ``--tcp-goal``: to the TCP point instead, snapping to an
  IK solution seeded at grid states within ``--snap-radius`` of it
  (:class:`~armtwin.rl.lattice.TcpGoal`), the mode a workspace heuristic guides;
- RRT-Connect: ``og.SimpleSetup`` with the goal states as ``ob.GoalStates``, ``solve`` then
  ``simplifySolution`` (OMPL's shortcutting and smoothing).

Printed: the planning time per goal (median; ratio lattice / RRT-Connect; with and without the
path post-processing), the joint-space path length (Euclidean, rad), the collision checks, and
the collisions found when every path is re-checked densely (every 0.005 rad).

**hebi-rrr** in its default scene: the table planner (a 24^3 table filled once, then
:func:`armtwin.rl.paths.path_to_pose` per goal: the table's moves proven by the twin's clearance)
against the lattice with the twin's ``in_collision`` and moves sampled every
``--hebi-resolution`` rad, on the same random reachable goals (the free IK branches of each); both
paths shortcut with the same ``move_free``.

Run: ``python benchmarks/bench_lattice.py`` (``--goals 20``; ``--quick`` for 5 goals each;
``--json FILE`` writes the figures).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any, cast

import numpy as np
import pybullet_data

from armtwin.rl.ik import ik_branches, ik_from_seed
from armtwin.rl.lattice import JointGoals, Lattice, TcpGoal, LazyChecks, path_length, plan_lattice, shortcut
from armtwin.rl.lattice_heuristics import VoxelField, joint_heuristic, max_heuristic, reach_box, tcp_rates, \
    workspace_heuristic
from armtwin.twin import new_direct_client, parse_scene
from armtwin.twin.model_collision import ModelCollision
from armtwin.twin.voxels import scene_occupancy
from armtwin.urdf import load_urdf

ARMS = {"kuka": "kuka_iiwa/model.urdf", "xarm": "xarm/xarm6_robot.urdf"}
BOX_SCENE = """
name = "box-between"
description = "a box between the upright home pose and the goals behind it"
[ground]
z = 0.0
[[obstacle]]
name = "box"
shape = "box"
size = [0.2, 0.6, 0.5]
position = [0.55, 0.0, 0.25]
"""
DENSE_RAD = 0.005
VOXEL_M = 0.05


def bisection_order(n: int) -> list[int]:
    """Interior sample indices 1..n-1 of a segment in bisection order (the middle first): a
    blocked segment is usually refused after a few checks (OMPL's motion validator does the same)."""
    out, seen, level = [], set(), [(0, n)]
    while level:
        nxt = []
        for a, b in level:
            if b - a < 2:
                continue
            m = (a + b) // 2
            if m not in seen:
                seen.add(m)
                out.append(m)
            nxt += [(a, m), (m, b)]
        level = nxt
    return out


def sampled_move_free(collides, resolution: float):
    def move_free(a, b) -> bool:
        n = int(np.ceil(np.linalg.norm(b - a) / resolution))
        return not any(collides(a + (b - a) * (i / n)) for i in bisection_order(n))
    return move_free


def dense_collisions(collides, path) -> int:
    bad = 0
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / DENSE_RAD)))
        bad += sum(bool(collides(a + (b - a) * t)) for t in np.linspace(0.0, 1.0, n + 1))
    return bad


def rrt_connect(model, collides, start, goals, resolution: float, timeout: float, seed: int):
    """(path (N, n) or None, planning s, simplification s) by OMPL's RRT-Connect."""
    from ompl import base as ob, geometric as og, util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(seed)
    n = model.nq
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for j in range(n):
        bounds.setLow(j, float(model.lower[j]))
        bounds.setHigh(j, float(model.upper[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: not collides(np.array([cast(Any, s)[j] for j in range(n)])))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(resolution / space.getMaximumExtent())
    st: Any = space.allocState()            # OMPL's states index like arrays (its stubs say otherwise)
    for j in range(n):
        st[j] = float(start[j])
    ss.setStartState(st)
    goal = ob.GoalStates(si)
    for g in goals:
        gs: Any = space.allocState()
        for j in range(n):
            gs[j] = float(g[j])
        goal.addState(gs)
    ss.setGoal(goal)
    ss.setPlanner(og.RRTConnect(si))
    t0 = time.perf_counter()
    solved = ss.solve(timeout)
    t1 = time.perf_counter()
    if not solved or not ss.haveExactSolutionPath():
        return None, t1 - t0, 0.0
    ss.simplifySolution()
    t2 = time.perf_counter()
    p = ss.getSolutionPath()
    path = np.array([[cast(Any, p.getState(i))[j] for j in range(n)] for i in range(p.getStateCount())])
    return path, t1 - t0, t2 - t1


def urdf_arm(args) -> dict:
    model = load_urdf(os.path.join(pybullet_data.getDataPath(), ARMS[args.arm]))
    scene = parse_scene(BOX_SCENE)
    cid = new_direct_client()
    mc = ModelCollision(model, scene, cid)
    collides = mc.collides
    move_free = sampled_move_free(collides, args.resolution)
    home = np.clip(np.zeros(model.nq), model.lower, model.upper)
    bins = args.bins if args.step is None else np.ceil((model.upper - model.lower) / args.step).astype(int) + 1
    lattice = Lattice(model.lower, model.upper, bins)
    lo, hi = reach_box(model)
    occ, origin = scene_occupancy(scene, lo, hi, VOXEL_M, client=cid)
    rates = tcp_rates(model)
    rng = np.random.default_rng(args.seed)
    rows = []
    print(f"{model.name} ({model.nq} joints), a box between home and the goals; {args.goals} goals, lattice "
          f"{' x '.join(map(str, lattice.shape))} bins, epsilon {args.epsilon}, motions sampled every {args.resolution} rad")
    while len(rows) < args.goals:
        q = rng.uniform(model.lower, model.upper)
        x = model.tcp(q)
        if x[0] < 0.6 or x[2] < 0.05 or collides(q) or move_free(home, q):
            continue
        branches = ik_branches(model, x, seed=len(rows))
        free = branches.q[[not collides(b) for b in branches.q]]
        if len(free) == 0:
            continue
        row: dict = {"target": x.round(4).tolist(), "goal_states": len(free)}
        # the lattice
        field = VoxelField(occ, origin, VOXEL_M, x)
        hj, hw = joint_heuristic(free), workspace_heuristic(model.tcp, field, rates, inflation=args.inflation)
        h = {"joint": hj, "workspace": hw, "both": max_heuristic(hj, hw)}[args.heuristic]
        goal = JointGoals(free)
        if args.tcp_goal:
            goal = TcpGoal(x, model.tcp, lambda s, x=x: ik_from_seed(model, x, s), radius=args.snap_radius)
        mc.checks = 0
        t0 = time.perf_counter()
        try:
            res = plan_lattice(lattice, home, goal, checks=LazyChecks(lambda s: not collides(s), move_free),
                               heuristic=h, epsilon=args.epsilon, max_expansions=args.max_expansions,
                               timeout=args.timeout)
            t1 = time.perf_counter()
            short = shortcut(res.q, move_free)
            t2 = time.perf_counter()
            row.update(lattice_ok=True, lattice_plan_s=t1 - t0, lattice_s=t2 - t0, lattice_checks=mc.checks,
                       lattice_expanded=res.stats.expanded, lattice_raw_len=path_length(res.q),
                       lattice_len=path_length(short),
                       lattice_tcp_err=float(np.linalg.norm(model.tcp(short[-1]) - x)))
            row["lattice_collisions"] = dense_collisions(collides, short)
        except Exception as exc:                  # an ArmtwinError: counted as a failure, said why
            row.update(lattice_ok=False, lattice_s=time.perf_counter() - t0, lattice_error=str(exc)[:200])
        # RRT-Connect
        mc.checks = 0
        path, plan_s, simp_s = rrt_connect(model, collides, home, free, args.resolution, args.timeout,
                                           args.seed + len(rows))
        row.update(rrt_ok=path is not None, rrt_plan_s=plan_s, rrt_s=plan_s + simp_s, rrt_checks=mc.checks)
        if path is not None:
            row.update(rrt_len=path_length(path), rrt_collisions=dense_collisions(collides, path),
                       rrt_tcp_err=float(np.linalg.norm(model.tcp(path[-1]) - x)))
        rows.append(row)
        print(f"  goal {len(rows):2d} {fmt(row)}", flush=True)
    mc.remove()
    return summarise(rows, "rrt")


def fmt(row: dict) -> str:
    lat = (f"lattice {row['lattice_s']:.3f} s len {row['lattice_len']:.2f} ({row['lattice_expanded']} exp, "
           f"{row['lattice_checks']} checks)" if row.get("lattice_ok") else f"lattice FAILED ({row.get('lattice_error')})")
    base = "rrt" if "rrt_ok" in row else "table"
    ok = row.get(f"{base}_ok")
    other = (f"{base} {row[f'{base}_s']:.3f} s len {row[f'{base}_len']:.2f}" +
             (f" ({row['rrt_checks']} checks)" if base == "rrt" else "") if ok else f"{base} FAILED")
    return f"{lat} | {other}"


def summarise(rows: list[dict], base: str) -> dict:
    both = [r for r in rows if r.get("lattice_ok") and r.get(f"{base}_ok")]
    out = {"goals": len(rows), "lattice_solved": sum(bool(r.get("lattice_ok")) for r in rows),
           f"{base}_solved": sum(bool(r.get(f"{base}_ok")) for r in rows), "rows": rows}
    if both:
        med = lambda k: statistics.median(r[k] for r in both)  # noqa: E731
        out.update(lattice_median_s=med("lattice_s"), base_median_s=med(f"{base}_s"),
                   lattice_median_len=med("lattice_len"), base_median_len=med(f"{base}_len"),
                   shorter=sum(r["lattice_len"] < r[f"{base}_len"] for r in both), compared=len(both),
                   lattice_collisions=sum(r["lattice_collisions"] for r in both),
                   base_collisions=sum(r[f"{base}_collisions"] for r in both),
                   lattice_max_tcp_err=max(r["lattice_tcp_err"] for r in both))
        out["time_ratio"] = out["lattice_median_s"] / out["base_median_s"]
        out["len_ratio"] = out["lattice_median_len"] / out["base_median_len"]
        out["lattice_median_raw_len"] = med("lattice_raw_len")
        if base == "rrt":
            out.update(lattice_median_plan_s=med("lattice_plan_s"), base_median_plan_s=med("rrt_plan_s"),
                       lattice_median_checks=med("lattice_checks"), base_median_checks=med("rrt_checks"))
        else:
            out["base_median_raw_len"] = med("table_raw_len")
    return out


def hebi(args) -> dict:
    from armtwin.rl.grid import Grid
    from armtwin.rl.paths import path_to_pose
    from armtwin.rl.table import build_table
    from armtwin.twin import Twin
    from armtwin.urdf import load_robot

    ps = load_robot("hebi-rrr")
    twin = Twin(ps, "default")
    model = ps.model()
    collides = twin.in_collision
    move_free = sampled_move_free(collides, args.hebi_resolution)
    t0 = time.perf_counter()
    table = build_table(twin, Grid.for_robot(ps, 24), cache_dir=False, progress=False)
    fill_s = time.perf_counter() - t0
    lattice = Lattice(ps.lower, ps.upper, 24)
    rng = np.random.default_rng(args.seed + 1)
    rows = []
    print(f"hebi-rrr, default scene: the 24^3 table (filled once in {fill_s:.2f} s) against the lattice, "
          f"{args.hebi_goals} goals")
    while len(rows) < args.hebi_goals:
        q = rng.uniform(ps.lower, ps.upper)
        if collides(q):
            continue
        x = model.tcp(q)
        free = ik_branches(model, x).q
        free = free[[not collides(b) for b in free]]
        if len(free) == 0:
            continue
        row: dict = {"target": x.round(4).tolist()}
        t0 = time.perf_counter()
        try:
            res = plan_lattice(lattice, ps.home, JointGoals(free), lambda s: not collides(s), move_free,
                               epsilon=args.epsilon, max_expansions=args.max_expansions, timeout=args.timeout)
            short = shortcut(res.q, move_free)
            row.update(lattice_ok=True, lattice_s=time.perf_counter() - t0, lattice_len=path_length(short),
                       lattice_raw_len=path_length(res.q), lattice_expanded=res.stats.expanded, lattice_checks=res.stats.state_checks + res.stats.move_checks,
                       lattice_collisions=dense_collisions(collides, short),
                       lattice_tcp_err=float(np.linalg.norm(model.tcp(short[-1]) - x)))
        except Exception as exc:
            row.update(lattice_ok=False, lattice_error=str(exc)[:200])
        t0 = time.perf_counter()
        for qg in free:                          # the table's exact approach: the first branch it joins
            try:
                path = path_to_pose(table, ps.home, qg, segment_collides=lambda a, b: not move_free(a, b))
            except Exception:
                continue
            short = shortcut(path, move_free)
            row.update(table_ok=True, table_s=time.perf_counter() - t0, table_len=path_length(short),
                       table_raw_len=path_length(path), table_collisions=dense_collisions(collides, short))
            break
        else:
            row.update(table_ok=False)
        rows.append(row)
        print(f"  goal {len(rows):2d} {fmt(row)}", flush=True)
    twin.close()
    out = summarise(rows, "table")
    out["table_fill_s"] = fill_s
    return out


def report(arm: dict | None, hb: dict | None) -> None:
    if arm and "time_ratio" in arm:
        print(f"\nURDF arm: solved lattice {arm['lattice_solved']}/{arm['goals']}, RRT-Connect {arm['rrt_solved']}/"
              f"{arm['goals']}; on the {arm['compared']} both solved:")
        print(f"  planning time, median: lattice {arm['lattice_median_s']:.3f} s, RRT-Connect {arm['base_median_s']:.3f} s "
              f"(both with their path post-processing): ratio {arm['time_ratio']:.2f}")
        print(f"  without post-processing: lattice {arm['lattice_median_plan_s']:.3f} s, RRT-Connect "
              f"{arm['base_median_plan_s']:.3f} s")
        print(f"  collision checks, median: lattice {arm['lattice_median_checks']:.0f}, RRT-Connect "
              f"{arm['base_median_checks']:.0f}")
        print(f"  joint-space length, median: lattice {arm['lattice_median_len']:.2f} rad (before shortcut "
              f"{arm['lattice_median_raw_len']:.2f}), RRT-Connect {arm['base_median_len']:.2f} rad: ratio "
              f"{arm['len_ratio']:.2f}; lattice shorter on {arm['shorter']}/{arm['compared']}")
        print(f"  dense re-check ({DENSE_RAD} rad): lattice {arm['lattice_collisions']} colliding states, RRT-Connect "
              f"{arm['base_collisions']}; lattice final TCP error at most {1000 * arm['lattice_max_tcp_err']:.2g} mm")
    if hb and "time_ratio" in hb:
        print(f"\nhebi-rrr: solved lattice {hb['lattice_solved']}/{hb['goals']}, table {hb['table_solved']}/{hb['goals']}; "
              f"table fill {hb['table_fill_s']:.2f} s once")
        print(f"  per goal, median: lattice {hb['lattice_median_s']:.3f} s, table {hb['base_median_s']:.3f} s "
              f"(ratio {hb['time_ratio']:.2f}; both with the shortcut)")
        print(f"  joint-space length, median: lattice {hb['lattice_median_len']:.2f} rad (grid path "
              f"{hb['lattice_median_raw_len']:.2f}), table {hb['base_median_len']:.2f} rad (grid path "
              f"{hb['base_median_raw_len']:.2f}); lattice shorter on {hb['shorter']}/{hb['compared']}")
        print(f"  dense re-check: lattice {hb['lattice_collisions']}, table {hb['base_collisions']} colliding states")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--arm", choices=sorted(ARMS), default="kuka")
    ap.add_argument("--goals", type=int, default=20)
    ap.add_argument("--hebi-goals", type=int, default=20)
    ap.add_argument("--bins", type=int, default=24)
    ap.add_argument("--step", type=float, help="rad per bin instead of --bins (bins from each joint's range)")
    ap.add_argument("--epsilon", type=float, default=3.0)
    ap.add_argument("--heuristic", choices=["both", "joint", "workspace"], default="joint",
                    help="the lattice's heuristic on the URDF arm (both: the larger of the two)")
    ap.add_argument("--tcp-goal", action="store_true",
                    help="the lattice plans to the TCP point (snapping to IK near it) instead of the IK branches")
    ap.add_argument("--snap-radius", type=float, default=0.05)
    ap.add_argument("--inflation", type=float, default=1.0, help="of the workspace heuristic")
    ap.add_argument("--resolution", type=float, default=0.05, help="rad between motion samples (both planners)")
    ap.add_argument("--hebi-resolution", type=float, default=0.02)
    ap.add_argument("--max-expansions", type=int, default=20_000)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="5 goals each")
    ap.add_argument("--skip-hebi", action="store_true")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    if args.quick:
        args.goals = args.hebi_goals = 5
    arm = urdf_arm(args) if args.goals > 0 else None
    hb = hebi(args) if args.hebi_goals > 0 and not args.skip_hebi else None
    report(arm, hb)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"args": vars(args), "urdf_arm": arm, "hebi": hb}, fh, indent=1)
    sys.stdout.flush()
    sys.stderr.flush()
    # OMPL's nanobind bindings print reference-leak notes at interpreter shutdown; the figures are out
    os._exit(0)


if __name__ == "__main__":
    main()
