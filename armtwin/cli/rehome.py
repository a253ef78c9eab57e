"""``armtwin rehome``: bring the arm home along a planned path, or set a Makeblock board's servo zero."""

from __future__ import annotations

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec

from .common import add_json_arg, add_robot_args, add_scene_arg, json_report, positive_float, print_json, \
    robot_from_args, scene_from_args
from .hil import _add_backend_args, _add_plan_args, _backend, _plan_table, check_arm


def register_rehome(sub) -> None:
    p = sub.add_parser(
        "rehome", help="bring the arm home along a planned path (after a board restart), or set its servo zero",
        description="Bring the arm home: read where it stands, plan a collision-free path to the robot's home pose "
        "on the twin's transition table and drive it through the safety layer (what a board restart mid-session "
        "asks for). With --zero (Makeblock) nothing moves: the arm stands at its zero pose (every servo at the "
        "angle the parameter set's mapping calls zero, the linear axis at its top stop) and the board makes the "
        "servos' angles there their zero (ZERO).")
    add_robot_args(p)
    add_scene_arg(p)
    _add_backend_args(p)
    p.add_argument("--zero", action="store_true",
                   help="makeblock: set the servos' zero where the arm stands (it must stand at its zero pose); "
                   "nothing moves")
    p.add_argument("--settle-tol", type=positive_float, default=0.01, metavar="RAD", help="settling tolerance")
    _add_plan_args(p)
    add_json_arg(p, "where the arm ended")
    p.set_defaults(func=cmd_rehome)


def cmd_rehome(args) -> int:
    from armtwin.bridge import SafeArm, execute_path
    from armtwin.twin import Twin
    from armtwin.workflows.travel import path_to_pose

    if args.backend == "replay":
        raise ArmtwinError("rehome moves the arm; a replayed recording cannot be commanded")
    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    backend = _backend(args, ps, scene)
    if args.zero:
        if args.backend != "makeblock":
            raise ArmtwinError(f"--zero sets a Makeblock board's servo zero; got --backend {args.backend} (its joints "
                               "have no zero to set from here)")
        with backend:
            check_arm(backend, args.backend)
            backend.rehome(zero=True)
            q = backend.read().q
        if args.json:
            print_json(json_report("rehome", ps, backend=args.backend, zeroed=True, path_points=0, final_q=q))
        else:
            print(f"servo zero set where the arm stands; it now reads {fmt_vec(q)}")
        return 0
    if args.backend != "sim":
        check_arm(backend, args.backend)          # before the table fill
    with Twin(ps, scene) as twin:
        table = _plan_table(args, twin)
        with backend:
            arm = SafeArm(backend, twin)
            start = arm.read().q
            path = path_to_pose(table, twin, start, ps.home)
            report = execute_path(arm, path, settle_tol=args.settle_tol)
    if args.json:
        print_json(json_report("rehome", ps, backend=args.backend, zeroed=False, start_q=start, path_points=len(path),
                               duration_s=report.duration_s, final_q=report.final_q, home_q=ps.home))
    else:
        print(f"home {fmt_vec(report.final_q)} (planned {fmt_vec(ps.home)}) from {fmt_vec(start)} along {len(path)} "
              f"path points in {report.duration_s:.1f} s")
    return 0
