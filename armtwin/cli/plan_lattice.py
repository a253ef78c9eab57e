"""The lattice mode of ``armtwin train`` and ``armtwin run``: plans where no table fits, and the
path files they write and read (:mod:`armtwin.workflows.plan_any`)."""

from __future__ import annotations

import sys
import time

import numpy as np

from armtwin.errors import ArmtwinError

from .common import add_q_arg, fmt_vec, int_range, json_report, positive_float, print_json

LATTICE_FLAGS = ("max_expansions", "timeout", "epsilon", "start")


def add_lattice_args(p, *, start: bool = True) -> None:
    g = p.add_argument_group("lattice search", "Where the table of bins^n states does not fit (or with --planner "
                             "lattice): weighted A* on the same grid, states and moves checked by the twin when "
                             "the search reaches them, then the exact final approach onto an IK branch of the goal.")
    g.add_argument("--max-expansions", type=int_range(1, 100_000_000, "max-expansions"), metavar="N",
                   help="stop the search after N expanded states (default 100000)")
    g.add_argument("--timeout", type=positive_float, metavar="S", help="stop the search after S seconds")
    g.add_argument("--epsilon", type=_epsilon, metavar="E",
                   help="weighted A*'s inflation >= 1: the path costs at most E times the optimum (default 3)")
    if start:
        add_q_arg(g, "--start", what="the plan's start joint state", default_text="the robot's home pose")


def _epsilon(text: str) -> float:
    from .common import _Number

    return float(_Number("epsilon", ge=1.0)(text))


def check_lattice_flags(args, mode: str, *, start: bool = True) -> None:
    """The lattice's options given to a table plan are one error (they would do nothing).
    ``start``: whether ``--start`` is the lattice's (False where it places the simulated arm)."""
    flags = LATTICE_FLAGS if start else tuple(f for f in LATTICE_FLAGS if f != "start")
    given = [f for f in flags if getattr(args, f, None) is not None]
    if mode != "lattice" and given:
        raise ArmtwinError(f"--{given[0].replace('_', '-')} applies to the lattice search; the table planner runs here "
                           "(give --planner lattice, or leave the option out)")


class SearchProgress:
    """States expanded so far, on one line of a terminal's stderr (nothing when it is not one)."""

    def __init__(self, stream=None):
        self.stream = sys.stderr if stream is None else stream
        self.live = bool(getattr(self.stream, "isatty", lambda: False)())
        self.shown = False

    def __call__(self, stats) -> None:
        if self.live:
            self.stream.write(f"\rlattice search: {stats.line()}")
            self.stream.flush()
            self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
            self.shown = False


def cmd_train_lattice(args, ps, scene, reason: str) -> int:
    """``train`` on the lattice: the path file ``args.output``."""
    from armtwin.workflows.plan_any import train_lattice

    if args.samples is not None:
        raise ArmtwinError("--samples fills sampled tables; the lattice search builds none (expected the table "
                           "planner: fewer bins, or leave --samples out)")
    if args.workers is not None or args.scheduler is not None:
        raise ArmtwinError("--workers and --scheduler spread table fills; the lattice search fills no table")
    progress = SearchProgress()
    try:
        done = train_lattice(ps, scene, np.asarray(args.goal, dtype=float), args.bins, output=args.output,
                             start=args.start, tolerance=args.tolerance, epsilon=args.epsilon,
                             max_expansions=args.max_expansions, timeout=args.timeout, reason=reason,
                             progress=progress)
    finally:
        progress.close()
    plan, s = done.plan, done.summary
    summary = json_report("train", ps, output=args.output, scene=scene.name, mode="lattice", planner="lattice",
                          reason=reason, bins=[int(b) for b in np.atleast_1d(args.bins)], start_q=done.start,
                          goal_m=np.asarray(args.goal, dtype=float), exact=True, ik_branches=plan.found_branches,
                          free_branches=plan.free_branches, goal_tcp_error_m=plan.tcp_error, final_q=plan.path_q[-1],
                          seconds=round(done.seconds, 3), **s)
    if args.json:
        print_json(summary)
    else:
        print(f"{ps.name} in scene {scene.name}: lattice search (weighted A*, epsilon {s['epsilon']:g}) because "
              f"{reason}")
        print(f"{s['expanded']:,} states expanded, {s['generated']:,} generated, {s['state_checks']:,} state and "
              f"{s['move_checks']:,} move checks in {s['search_seconds']:.2f} s; path of {s['waypoints']} waypoints "
              f"({s['search_waypoints']} before the shortcut), {s['path_length_rad']:.3f} rad")
        print(f"exact final approach onto one of the goal's {plan.free_branches} free IK branches (of "
              f"{plan.found_branches}): TCP error {1000 * plan.tcp_error:.2g} mm (IK tolerance 0.5 mm)")
        print(f"wrote {args.output}")
    return 0


def cmd_run_path(args) -> int:
    """``run`` of a path file: joined from ``--start`` (default its start), every segment proven
    again in the twin; exit 0 when it ends within the file's tolerance of the goal, free."""
    from armtwin.rl.path_io import load_path_file
    from armtwin.twin import Twin
    from armtwin.workflows.plan_any import join_path, verify_path

    from .plan import GOAL_RGBA, _play, _render

    pf = load_path_file(args.policy)
    ps, scene = pf.ps, pf.scene()
    q0 = pf.start if args.start is None else ps.check_q(args.start, what="--start")
    t0 = time.perf_counter()
    with Twin(ps, scene) as twin:
        if twin.in_collision(q0):
            raise ArmtwinError(f"start state {np.round(q0, 4).tolist()} collides ({twin.contacts(q0)}); "
                               "expected a free joint state")
        path_q, lead = join_path(twin, q0, pf.path_q, pf.lattice)
        free, why = verify_path(twin, path_q)
        tcp = np.asarray(twin.tcp(path_q[-1]), dtype=float)
        _render(args, twin, path_q, points=[(pf.goal, GOAL_RGBA)])
    dist = float(np.linalg.norm(tcp - pf.goal))
    reached = bool(free and dist <= pf.tolerance + 1e-9)
    _play(args, ps, scene, path_q, [("goal", pf.goal, pf.tolerance)])
    if args.json:
        print_json(json_report("run", ps, mode="lattice", steps=len(path_q) - 1, lead_in_points=lead,
                               final_q=path_q[-1], final_tcp=tcp, goal=pf.goal, distance=dist, tcp_error_m=dist,
                               exact=True, reached=reached, collided=not free, why=why or None,
                               seconds=round(time.perf_counter() - t0, 3), path=path_q))
    else:
        state = "reached the goal" if reached else ("collided" if not free else "did not reach the goal")
        joined = f", joined from --start with {lead} points" if lead else ""
        k = len(path_q) - 1
        print(f"{k} straight segment{'' if k == 1 else 's'}{joined}, every one proven free in the twin" if free else
              f"the path is not free in this twin: {why}")
        print(f"{state} (lattice path, exact final approach: TCP error {1000 * dist:.2g} mm); final TCP "
              f"{fmt_vec(tcp)} m, goal {fmt_vec(pf.goal)}")
        if args.render:
            print(f"wrote {args.render}")
    return 0 if reached else 1
