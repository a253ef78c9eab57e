"""``armtwin train``, ``armtwin run`` and ``armtwin pick-place``: discrete planning in the twin."""

from __future__ import annotations

import time

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.text import shown

from .common import (_Number, add_force_arg, add_q_arg, add_robot_args, add_scene_arg, check_distinct_outputs,
                     check_fill_cost, check_grid_cost, check_output, coordinate, distance,
                     finite_float, fmt_vec, int_range, open_unit_float, positive_int, print_json,
                     require_file, robot_from_args, scene_from_args, seed_int)

DEFAULT_BINS = 24


def register(sub) -> None:
    p = sub.add_parser("train", help="fill the twin's transition table and plan a policy to a goal point")
    add_robot_args(p)
    add_scene_arg(p)
    p.add_argument("--goal", nargs=3, type=coordinate, required=True, metavar=("X", "Y", "Z"), help="target TCP (m)")
    _grid_args(p, per_joint=True)
    p.add_argument("--planner", choices=("value", "policy", "shortest", "lattice"), default=None,
                   help="value iteration, policy iteration or exact shortest path on the table, or the lattice "
                   "search (default: shortest where the table of bins^n states fits, else lattice)")
    p.add_argument("--gamma", type=open_unit_float, default=0.95, help="discount in (0, 1) (default 0.95)")
    p.add_argument("-o", "--output", required=True, metavar="POLICY.npz", help="policy file to write")
    add_force_arg(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    _uncertainty_args(p)
    from .plan_lattice import add_lattice_args

    add_lattice_args(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("run", help="roll a trained policy out in the twin")
    p.add_argument("policy", metavar="POLICY.npz")
    add_q_arg(p, "--start", what="start joint state", default_text="the robot's home pose")
    p.add_argument("--max-steps", type=int_range(1, 10_000_000), default=10_000)
    _out_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("pick-place", help="plan the paper's pick-and-place task and run it in the twin or on an arm",
                       description="Plan pre-grasp, approach, grip, lift, carry, lower, release, retreat and home "
                       "on the twin's tables; without --backend run it in the twin, with one drive the arm through "
                       "the safety layer and its gripper. Exit 0 only when the whole sequence completed.")
    add_robot_args(p)
    add_scene_arg(p)
    p.add_argument("--pick", nargs=3, type=coordinate, required=True, metavar=("X", "Y", "Z"))
    p.add_argument("--place", nargs=3, type=coordinate, required=True, metavar=("X", "Y", "Z"))
    add_q_arg(p, "--home", what="the task's home joint state (start and end)", default_text="the robot's home pose")
    p.add_argument("--held-radius", type=distance, default=None,
                   help="held sphere radius (m) (default: the robot family's, 0.02 for rrr, 0.01 for rrp)")
    p.add_argument("--approach", type=distance, default=0.04, metavar="M",
                   help="height of the pre-grasp and pre-place points above the pick and place points (m, default "
                   "0.04; shortened when out of reach)")
    _grid_args(p)
    p.add_argument("--planner", choices=("table", "lattice"), default=None,
                   help="plan the legs on the twin's tables or with the lattice search (default: the tables where "
                   "bins^n states fit, else the lattice)")
    from .plan_lattice import add_lattice_args

    add_lattice_args(p, start=False)
    _out_args(p)
    p.add_argument("-o", "--output", metavar="TASK.npz", help="write the planned path and gripper events (execute runs it)")
    from .arm_task import add_gripper_arg
    from .hil import add_backend_args, add_stream_args

    add_backend_args(p)
    add_stream_args(p, output=False)
    add_gripper_arg(p)
    from .correct import add_correct_args

    add_correct_args(p)
    p.set_defaults(func=cmd_pick_place, backend=None)


def _uncertainty_args(p):
    g = p.add_argument_group("uncertainty and clusters", "Collision probabilities from the parameter set's "
                             "[uncertainty], plans that avoid what is likely to collide, fills on a Dask cluster "
                             "(armtwin[cluster]).")
    g.add_argument("--samples", type=positive_int, metavar="K",
                   help="also fill K tables of twins whose lengths are drawn from the set's [uncertainty] and "
                   "store each state's and move's collision probability")
    g.add_argument("--robust", type=_Number("probability", ge=0.0, le=1.0), metavar="P",
                   help="with --samples: plan as if every state and move that collides in more than this "
                   "fraction of the sampled twins collides (default 0: free in every sampled twin)")
    g.add_argument("--seed", type=seed_int, metavar="S", help="with --samples: seed of the draws (default 0)")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int_range(1, 4096, "workers"), metavar="N",
                       help="fill on a Dask LocalCluster of N processes (default with --samples: the cores, at "
                       "most one per fill; 1: in this process)")
    where.add_argument("--scheduler", metavar="ADDR",
                       help="fill on an existing Dask cluster: its scheduler tcp://HOST:PORT or tls://HOST:PORT, or a "
                       "scheduler file (it must be trusted like code: Dask ships pickles; see docs/planning.md)")
    for flag, what in (("--tls-ca-file", "the CA certificate that signed the cluster's certificates"),
                       ("--tls-cert", "this client's certificate"), ("--tls-key", "this client's private key")):
        g.add_argument(flag, metavar="PEM", help=f"with a tls:// --scheduler: {what} (default: Dask's "
                       "distributed.comm.tls configuration)")


def _cluster(args, grid):
    """The Dask client the fills of ``grid`` run on (None: this process)."""
    import contextlib
    import os

    from armtwin.rl.cluster import open_client

    tls = (args.tls_ca_file, args.tls_cert, args.tls_key)
    if any(t is not None for t in tls) and args.scheduler is None:
        raise ArmtwinError("--tls-ca-file, --tls-cert and --tls-key go with a tls:// --scheduler")
    if args.scheduler is not None:
        from armtwin.rl.cluster import tls_security

        security = tls_security(*tls) if any(t is not None for t in tls) else None
        return open_client(scheduler=args.scheduler, quiet=True, security=security)
    # default with --samples: the cores, but no more processes than fills (the nominal one and K)
    n = args.workers if args.workers is not None else (min(os.cpu_count() or 1, args.samples + 1) if args.samples else 1)
    if n > 1:       # each local worker holds one fill while this process holds the nominal table
        check_fill_cost(args.ps, grid, args.obstacles, f"bins {' x '.join(map(str, grid.shape))} on {n} local workers",
                        tables=n + 1)
    return open_client(workers=n, quiet=True) if n > 1 else contextlib.nullcontext(None)


def _grid_args(p, per_joint: bool = False):
    if per_joint:
        p.add_argument("--bins", type=positive_int, nargs="+", default=[DEFAULT_BINS], metavar="N",
                       help=f"grid bins per joint: one value, or one per joint (default {DEFAULT_BINS}; a URDF "
                       "robot of many joints needs few, or a sub-chain: --tip)")
    else:
        p.add_argument("--bins", type=positive_int, default=DEFAULT_BINS, help=f"grid bins per joint (default {DEFAULT_BINS})")
    p.add_argument("--tolerance", type=distance, default=None,
                   help="goal radius (m) (default: the robot family's, 0.03 for rrr, 0.015 for rrp)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the table cache")


def _out_args(p):
    p.add_argument("--render", metavar="OUT.gif", help="write an animation (GIF)")
    add_force_arg(p)
    p.add_argument("--view", action="store_true", help="play the path in the live view (armtwin[view])")
    p.add_argument("--view-hold", type=finite_float, default=None, metavar="S",
                   help="with --view: keep the view open S seconds after the path played (default: until Ctrl-C)")
    p.add_argument("--json", action="store_true", help="print JSON")


def _grid(ps, bins, scene=None):
    """The grid of ``--bins``, its fill's memory and time checked before any work (among the
    obstacles of ``scene``)."""
    from armtwin.rl import Grid

    if isinstance(bins, list):
        if len(bins) not in (1, ps.nq):
            raise ArmtwinError(f"--bins takes one value or one per joint ({ps.nq}: {', '.join(ps.joint_names)}); "
                               f"got {len(bins)}")
        bins = bins[0] if len(bins) == 1 else tuple(bins)
    if np.min(bins) < 2:
        raise ArmtwinError(f"bins must be >= 2 per joint; got {bins}")
    n = int(np.prod(bins)) if isinstance(bins, tuple) else int(bins) ** ps.nq
    what = f"--bins {' '.join(map(str, np.atleast_1d(bins)))}"
    check_grid_cost(n, what)   # before any work: refuse what cannot fit
    grid = Grid.for_robot(ps, bins)
    check_fill_cost(ps, grid, 0 if scene is None else len(scene.obstacles), what)
    return grid


def cmd_train(args) -> int:
    from armtwin.rl import outcomes, plan, save_policy
    from armtwin.rl.approach import max_tcp_error
    from armtwin.rl.fill_tasks import slab_count
    from armtwin.rl.uncertainty import MAX_SAMPLES, fill_tables, robust_table
    from armtwin.twin import Twin

    check_output(args, args.output, what="policy file")
    if args.samples is not None and args.samples > MAX_SAMPLES:
        raise ArmtwinError(f"--samples must be at most {MAX_SAMPLES}; got {args.samples}")
    for flag in ("robust", "seed"):
        if getattr(args, flag) is not None and args.samples is None:
            raise ArmtwinError(f"--{flag} works on sampled twins; expected --samples K with it")
    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    if not 0 < args.gamma < 1:
        raise ArmtwinError(f"--gamma must be in (0, 1); got {args.gamma}")
    if args.samples and ps.uncertainty is None:
        raise ArmtwinError(f"--samples: {ps.name} has no [uncertainty]; expected the lengths' standard errors "
                           "(identify --write-params writes them; --set uncertainty.std.l2=0.002 sets one by hand)")
    from armtwin.workflows.plan_any import choose_planner

    from .plan_lattice import check_lattice_flags, cmd_train_lattice

    mode, reason = choose_planner(ps, args.bins, args.planner)
    check_lattice_flags(args, mode)
    if mode == "lattice":
        return cmd_train_lattice(args, ps, scene, reason)
    planner = args.planner or "shortest"
    grid = _grid(ps, args.bins, scene)
    args.ps, args.obstacles = ps, len(scene.obstacles)        # for the local workers' check
    tolerance = ps.task_tolerance if args.tolerance is None else args.tolerance
    t0 = time.perf_counter()
    with Twin(ps.with_uncertainty(None), scene) as twin:    # the table does not depend on the uncertainty
        from armtwin.rl.approach import exact_region, robust_approach
        from armtwin.rl.targets import check_target

        reach_q = check_target(twin, args.goal, "goal")
        with _cluster(args, grid) as client:
            workers = 0 if client is None else len(client.scheduler_info()["workers"])
            if client is not None and workers == 0:
                import sys

                sys.stderr.write(f"armtwin: warning: the Dask scheduler {shown(args.scheduler)} has no workers yet; "
                                 "the fills wait for them (start some with: dask worker ADDRESS)\n")
            table, probs = fill_tables(twin, grid, args.samples or 0, uncertainty=ps.uncertainty,
                                       seed=args.seed or 0, client=client, chunks=slab_count(grid, workers) if client else 1,
                                       cache_dir=False if args.no_cache else None)
        t1 = time.perf_counter()
        robust = args.robust or 0.0
        planned = table if probs is None else robust_table(table, probs, robust)
        # the exact final approach: the grid states that join a free IK branch of the goal on a
        # proven-free straight segment are the goal region; every plan ends on the branch
        try:
            approach = exact_region(twin, grid, planned.collides, args.goal, extra=reach_q)
            if probs is not None:       # the exact segments too: free in the sampled twins
                approach = robust_approach(approach, grid, ps, scene, probs.samples, probs.seed, robust)
        except ArmtwinError:
            if probs is None:
                raise
            n_goal = exact_region(twin, grid, table.collides, args.goal, extra=reach_q).n_states  # nominal error first
            raise ArmtwinError(f"--robust {robust:g}: all {n_goal} grid states that join the goal's IK branches, or "
                               f"their straight segments onto them, collide in more than {robust:g} of the "
                               f"{probs.samples} sampled twins; expected a larger --robust, or smaller standard errors "
                               "(identify the arm)") from None
        mask = approach.mask
        out = outcomes(planned, mask)
        rewards = (1.0, -1.0, 0.0)
        res = plan(planner, planned.next_state, out, rewards=rewards, gamma=args.gamma)
        home_reaches = _home_reaches(twin, planned, res, mask)
    t2 = time.perf_counter()
    save_policy(args.output, ps=ps, scene=scene, table=table, goal=args.goal, tolerance=tolerance,
                outcome=out, result=res, gamma=args.gamma, rewards=rewards, goal_mask=mask, probabilities=probs,
                robust=robust if probs is not None else None, approach=approach)
    summary = {"output": args.output, "robot": ps.name, "scene": scene.name, "states": grid.n_states,
               "colliding_states": int(table.collides.sum()), "tolerance": tolerance, "goal_states": int(mask.sum()),
               "reachable_states": int((res.value > 0).sum()), "planner": res.planner, "mode": "table",
               "reason": reason,
               "exact": True, "ik_branches": approach.goal.found, "free_branches": len(approach.goal),
               "goal_tcp_error_m": max_tcp_error(approach), "home_reaches_goal": home_reaches,
               "iterations": res.iterations, "table_seconds": round(t1 - t0, 3), "plan_seconds": round(t2 - t1, 3),
               "moves_refused": dict(table.meta.get("motion_refused", {}))}
    if client is not None or args.samples:
        summary.update(workers=workers, scheduler=args.scheduler, slabs=int(table.meta.get("slabs", 1)))
    if probs is not None:
        summary.update(samples=probs.samples, seed=probs.seed, robust=robust,
                       uncertain_states=int(probs.uncertain().sum()),
                       avoided_states=int((planned.collides & ~table.collides).sum()))
    if args.json:
        print_json(summary)
    else:
        print(f"{shown(ps.name)} in scene {shown(scene.name)}: {grid.n_states} states ({'x'.join(map(str, grid.shape))}), "
              f"{summary['colliding_states']} colliding")
        print(f"exact final approach: {summary['free_branches']} of the goal's {summary['ik_branches']} IK branches are "
              f"free; {summary['goal_states']} grid states join one on a proven-free straight segment (the goal "
              f"region); TCP error at the goal {1000 * summary['goal_tcp_error_m']:.2g} mm (IK tolerance 0.5 mm)")
        refused = summary["moves_refused"]
        if refused:
            from armtwin.rl.motion import MIN_GAP_M

            print(f"motion proof: {refused['contact'] + refused['unproven']} moves between free states refused, "
                  f"{refused['contact']} touching something, {refused['unproven']} unproven (they pass within "
                  f"{1000 * MIN_GAP_M:g} mm of travel of it)")
        if probs is not None:
            print(f"{probs.samples} sampled twins (seed {probs.seed}): {summary['uncertain_states']} states collide in "
                  f"some of them; the plan treats {summary['avoided_states']} more states (probability > {robust:g}) "
                  "and their moves as collisions")
        where = "" if client is None else (f" on {workers} Dask workers" + (f" ({shown(args.scheduler)})" if args.scheduler else ""))
        print(f"table {summary['table_seconds']:.3f} s{where}, {res.planner} planner {summary['plan_seconds']:.3f} s "
              f"({res.iterations} iterations); goal reachable from {summary['reachable_states']} states"
              + ("" if home_reaches else "; not from the home pose"))
        print(f"wrote {shown(args.output)}")
    return 0


def _home_reaches(twin, table, res, goal_mask) -> bool:
    """Whether the plan reaches the goal from the robot's home pose (joined on a proven-free segment)."""
    from armtwin.rl import entry_state
    from armtwin.rl.pickplace import segment_checker

    reach = goal_mask | (res.value > 0)
    try:
        entry_state(table, twin.params.home, segment_checker(twin), reachable=reach)
    except ArmtwinError:
        return False
    return True


def _play(args, ps, scene, path_q, points, risk=None):
    if args.view:
        import sys

        from armtwin.view import TwinView   # a missing viser is an ArmtwinError naming the extra

        with TwinView(ps, scene) as view:
            for name, xyz, tol in points:
                view.add_point(name, xyz, tol)
            view.show_path(np.asarray(ps.tcp(np.asarray(path_q, dtype=float))), risk=risk)
            sys.stderr.write(f"armtwin: live view at {view.url}\n")
            view.play(path_q)
            _hold(args.view_hold)


def _hold(seconds):
    """Keep the view up ``seconds`` (None: until Ctrl-C)."""
    try:
        if seconds is None:
            while True:
                time.sleep(3600)
        elif seconds > 0:
            time.sleep(seconds)
    except KeyboardInterrupt:
        pass


def _render(args, twin, path_q, points=(), held=None, held_radius=None):
    if args.render:
        from armtwin.io import check_output_path
        from armtwin.workflows.animation import save_path_animation

        # checked again before the long work's result is written: --force, else it must still be new
        check_output_path(args.render, force=bool(args.force), what="animation")
        save_path_animation(twin, path_q, args.render, points, held, held_radius)


def cmd_run(args) -> int:
    from armtwin.rl import load_policy
    from armtwin.rl.pickplace import segment_checker
    from armtwin.twin import Twin
    from armtwin.workflows.rollout import rollout_from

    require_file(args.policy, "policy file")
    check_output(args, args.render, args.policy, what="animation")
    from armtwin.rl.path_io import is_path_file

    if is_path_file(args.policy):
        from .plan_lattice import cmd_run_path

        return cmd_run_path(args)
    pf = load_policy(args.policy)
    ps, scene = pf.ps, pf.scene()
    q0 = ps.home if args.start is None else ps.check_q(args.start, what="--start")
    with Twin(ps, scene) as twin:
        if twin.in_collision(q0):
            raise ArmtwinError(f"start state {np.round(q0, 4).tolist()} collides ({twin.contacts(q0)}); "
                               "expected a free joint state")
        run = rollout_from(pf, q0, max_steps=args.max_steps, segment_collides=segment_checker(twin))
        collided = bool(np.any(twin.check_batch(run.path_q)[0]))
        tcp = twin.tcp(run.path_q[-1])
        _render(args, twin, run.path_q, points=[(pf.goal, GOAL_RGBA)])
    dist = float(np.linalg.norm(tcp - pf.goal))
    result = {"steps": run.steps, "final_q": run.path_q[-1], "final_tcp": tcp, "goal": pf.goal,
              "distance": dist, "tcp_error_m": dist, "exact": run.exact_q is not None,
              "reached": bool(run.succeeded and dist <= pf.tolerance + 1e-9),
              "collided": collided or run.failed, "path": run.path_q if args.json else None}
    from armtwin.workflows.risk import plan_risk

    risk = plan_risk(pf) if args.view else None
    _play(args, ps, scene, run.path_q, [("goal", pf.goal, pf.tolerance)],
          risk=None if risk is None else np.concatenate([risk[run.states[:1]], risk[run.states]]))
    if args.json:
        print_json(result)
    else:
        state = "reached the goal" if result["reached"] else ("collided" if result["collided"] else "did not reach the goal")
        how = " (exact final approach: TCP error " + f"{1000 * dist:.2g} mm)" if run.exact_q is not None else ""
        print(f"{result['steps']} steps, {state}{how}; final TCP {fmt_vec(tcp)} m, {dist:.4f} m from the goal "
              f"{fmt_vec(pf.goal)}")
        if args.render:
            print(f"wrote {shown(args.render)}")
    return 0 if result["reached"] else 1


GOAL_RGBA, PICK_RGBA, PLACE_RGBA = (0.1, 0.8, 0.2, 1.0), (0.95, 0.6, 0.1, 1.0), (0.2, 0.4, 0.95, 1.0)


def cmd_pick_place(args) -> int:
    from armtwin.rl.pickplace import plan_pick_place, task_stops
    from armtwin.twin import Twin

    check_distinct_outputs(("-o", args.output), ("--render", args.render))
    check_output(args, args.render, what="animation")
    check_output(args, args.output, what="task file")
    if args.backend is not None:
        from .hil import check_stream_outputs

        if args.backend == "replay":
            raise ArmtwinError("pick-place commands the arm; a replayed recording cannot be commanded")
        check_stream_outputs(args, args.output)
    elif args.log or args.foxglove is not None:
        raise ArmtwinError("--log and --foxglove record the arm's motion; expected them with --backend")
    from .correct import check_correct_args

    check_correct_args(args)
    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    from armtwin.workflows.plan_any import choose_planner

    from .plan_lattice import check_lattice_flags

    mode, reason = choose_planner(ps, args.bins, None if args.planner == "table" else args.planner)
    check_lattice_flags(args, mode, start=False)
    legs = None
    if mode == "lattice":
        from armtwin.rl.lattice import DEFAULT_EPSILON, DEFAULT_MAX_EXPANSIONS, Lattice
        from armtwin.rl.lattice_plan import grid_states, lattice_legs

        grid = None
        legs = lattice_legs(Lattice(ps.lower, ps.upper, grid_states(ps, args.bins)[1]),
                            epsilon=args.epsilon or DEFAULT_EPSILON,
                            max_expansions=args.max_expansions or DEFAULT_MAX_EXPANSIONS, timeout=args.timeout)
    else:
        grid = _grid(ps, args.bins, scene)
    backend = None
    if args.backend is not None:
        from .hil import backend_from_args, check_arm

        backend = backend_from_args(args, ps, scene)
        if args.backend != "sim":
            check_arm(backend, args.backend)      # before the tables: a wrong port or a dead arm fails at once
    t0 = time.perf_counter()
    with Twin(ps, scene) as twin:
        plan = plan_pick_place(twin, args.pick, args.place, home=args.home, bins=grid or args.bins,
                               tolerance=args.tolerance, held_radius=args.held_radius, approach=args.approach,
                               cache_dir=False if args.no_cache else None, legs=legs)
        stops = task_stops(twin, plan)
        path_q = plan.path_q()
        _render(args, twin, path_q, points=[(plan.pick, PICK_RGBA), (plan.place, PLACE_RGBA)],
                held=plan.held_mask(), held_radius=plan.held_radius)
    if args.output:
        from armtwin.workflows.pick_place import save_task

        save_task(args.output, plan, ps, scene)
    events = plan.gripper_events()
    if args.backend is None:
        by = {st["name"]: st for st in stops}
        result = {"ok": True, "backend": None, "pick_error_m": by["grip"]["tcp_error"],
                  "place_error_m": by["release"]["tcp_error"],
                  "gripper": [{"index": i, "action": a} for i, a in events], "seconds": round(time.perf_counter() - t0, 3)}
    else:
        from .arm_task import run_on_arm

        if args.correct:          # the plan follows the corrected twin (armtwin.workflows.live_plan)
            from .correct import run_task_correcting

            result = run_task_correcting(args, ps, scene, plan, grid, backend)
        else:
            result = run_on_arm(args, ps, scene, path_q, events, held_radius=plan.held_radius, pick=plan.pick,
                                place=plan.place, bins=grid if grid is not None else args.bins, backend=backend)
    _play(args, ps, scene, path_q, [("pick", plan.pick, plan.tolerance), ("place", plan.place, plan.tolerance)])
    if args.json:
        print_json(dict(result, stops=stops, path_length=len(path_q), planner=mode, reason=reason))
    else:
        print(f"pick {fmt_vec(plan.pick)} m -> place {fmt_vec(plan.place)} m; approach from "
              f"{1000 * plan.approach[0]:.0f} / {1000 * plan.approach[1]:.0f} mm above, held object radius "
              f"{1000 * plan.held_radius:.0f} mm; legs planned {'with the lattice search' if mode == 'lattice' else 'on the tables'}: "
              f"{reason}")
        for st in stops:
            print(f"{st['name']:9s} {st['action']:6s} q {fmt_vec(st['q'])}  TCP {fmt_vec(st['tcp'])}  "
                  f"error {st['tcp_error'] * 1000:.2f} mm  ({st['steps']} path steps)")
        if args.backend is not None:
            where = "true TCP" if args.backend == "sim" else "twin TCP at the measured joints"
            if result.get("lead_in_points"):
                print(f"the arm stood off the task's start: joined it with {result['lead_in_points']} path points "
                      "planned from where it stood")
            print(f"on the arm ({args.backend}, {where}): grasp {1000 * result['pick_error_m']:.1f} mm from the pick "
                  f"point, release {1000 * result['place_error_m']:.1f} mm from the place point; gripper "
                  + ", ".join(f"{e['action']} at {e['t']:.2f} s" for e in result["gripper"])
                  + f"; {result['seconds']:.2f} s" + ("" if result["ok"] else "; the gripper closed on nothing"))
        if args.render:
            print(f"wrote {shown(args.render)}")
        if args.output:
            print(f"wrote {shown(args.output)}")
        if result.get("correction") is not None:
            from .correct import print_correction

            print_correction(result["correction"])
    return 0 if result["ok"] else 1
