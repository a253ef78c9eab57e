"""``armtwin mirror | measure | execute``: the hardware-in-the-loop commands (armtwin.bridge)."""
from __future__ import annotations

import sys

import numpy as np

from armtwin.cli.common import (_Number, add_force_arg, add_robot_args, add_scene_arg, check_output, coordinate,
                                finite_float,
                                interrupted_status, positive_float, positive_int, require_file,
                                robot_from_args, scene_from_args, seed_int)
from armtwin.values import fmt_vec
from armtwin.errors import ArmtwinError
from armtwin.text import shown
from armtwin.urdf import apply_overrides, load_robot

#: grid bins of the table that measure (and suggest-poses) plan the arm's paths on
PLAN_BINS = 24
#: the option types of the simulated arm's and the mirror loop's numbers (what the bridge takes:
#: armtwin.bridge.sim.MAX_*, armtwin.bridge.mirroring.MIN_RATE_HZ / MAX_RATE_HZ)
FEEDBACK_NOISE = _Number("feedback_noise", ge=0.0, le=1.0)
TCP_NOISE = _Number("tcp_noise", ge=0.0, le=1.0)
LATENCY = _Number("latency", ge=0.0, le=10.0)
RATE = _Number("rate", ge=0.01, le=10_000.0)


def _add_backend_args(p) -> None:
    p.add_argument("--backend", choices=("sim", "hebi", "makeblock"), default="sim",
                   help="the arm: sim (a simulated true robot), hebi (hebi-py) or makeblock (serial)")
    p.add_argument("--port", metavar="DEV", help="serial port of the makeblock board (e.g. /dev/ttyUSB0)")
    p.add_argument("--true-set", dest="true_set", action="append", default=[], metavar="NAME=VALUE",
                   help="sim: make the true robot differ from ROBOT, e.g. l3=0.27 (repeatable)")
    p.add_argument("--feedback-noise", type=FEEDBACK_NOISE, default=0.0, metavar="RAD",
                   help="sim: joint feedback noise (std)")
    p.add_argument("--tcp-noise", type=TCP_NOISE, default=0.001, metavar="M",
                   help="sim: TCP measurement noise (std)")
    p.add_argument("--latency", type=LATENCY, default=0.0, metavar="S", help="sim: feedback latency (0..10 s)")
    p.add_argument("--seed", type=seed_int, default=None, help="sim: random seed (>= 0)")
    p.add_argument("--fast", action="store_true", help="sim: virtual clock (faster than real time)")
    p.add_argument("--family", default="Arm", help="hebi: module family (default Arm)")
    p.add_argument("--names", default="J1_base,J2_shoulder,J3_elbow",
                   help="hebi: module names base to tip, comma separated")
    p.add_argument("--imitation", action="store_true",
                   help="hebi: hebi-py's offline imitation group instead of modules on the LAN (its joints "
                   "follow the commands at once; try the HEBI path without an arm)")


def register(sub) -> None:
    p = sub.add_parser("mirror", help="mirror a real (or simulated) arm onto the twin, logging every sample")
    add_robot_args(p)
    add_scene_arg(p)
    _add_backend_args(p)
    p.add_argument("--rate", type=RATE, default=100.0, metavar="HZ", help="loop rate, 0.01..10000 (default 100)")
    p.add_argument("--log", metavar="FILE", help="log file: .csv or .jsonl (line-delimited JSON)")
    add_force_arg(p, "an existing log (it is started afresh)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--view", action="store_true", help="open a live 3D view (needs armtwin[view])")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--motion", choices=("sweep", "none"), default="sweep",
                   help="sim: what the simulated arm does while nothing commands it: sweep (a scripted, "
                   "collision-free swing about home; the default) or none (hold still)")
    p.set_defaults(func=cmd_mirror)

    p = sub.add_parser("measure", help="capture TCP measurements at poses for identification (resumable)")
    add_robot_args(p)
    add_scene_arg(p)
    _add_backend_args(p)
    p.add_argument("-o", "--output", required=True, metavar="CSV", help="measurement file (appended, never truncated)")
    p.add_argument("--poses", metavar="CSV", help="poses q1,q2,q3 per line (e.g. from suggest-poses); default: typed")
    p.add_argument("--tcp", default=None, metavar="SOURCE",
                   help="where TCP positions come from: 'sim' (default with --backend sim), 'prompt' (typed), "
                        "a file of x,y,z lines, or '-' (lines on stdin)")
    p.add_argument("--manual", action="store_true", help="the operator moves the arm by hand to each pose")
    p.add_argument("--settle-tol", type=positive_float, default=0.005, metavar="RAD", help="settling tolerance")
    _add_plan_args(p)
    p.set_defaults(func=cmd_measure)

    p = sub.add_parser("execute", help="run a planned path on the arm through the safety layer")
    p.add_argument("policy", metavar="POLICY.npz",
                   help="a policy file from 'armtwin train' (its path is rolled out from --start), a task file "
                   "from 'armtwin pick-place -o' (the path with its gripper actions), or an .npz with a joint path "
                   "'path_q' (N, 3) and the robot")
    p.add_argument("--start", nargs=3, type=finite_float, metavar="Q",
                   help="start joint state of the policy's rollout (default: the home pose)")
    p.add_argument("--robot", metavar="ROBOT", help="parameter set (default: the one stored in the file)")
    add_robot_args(p, positional=False)
    add_scene_arg(p)
    _add_backend_args(p)
    p.add_argument("--goal", nargs=3, type=coordinate, metavar=("X", "Y", "Z"),
                   help="goal TCP (m) to report the final distance to")
    from .arm_task import add_gripper_arg

    add_gripper_arg(p)
    p.add_argument("--log", metavar="FILE", help="log every cycle (.csv or .jsonl)")
    add_force_arg(p, "an existing log (it is started afresh)")
    p.add_argument("--settle-tol", type=positive_float, default=0.01, metavar="RAD", help="settling tolerance")
    p.add_argument("--view", action="store_true",
                   help="follow the arm in the live 3D view, with a ghost of the commanded target (armtwin[view])")
    p.set_defaults(func=cmd_execute)


def _add_plan_args(p) -> None:
    p.add_argument("--plan-bins", type=positive_int, default=PLAN_BINS, metavar="N",
                   help=f"grid bins per joint of the table the arm's paths are planned on (default {PLAN_BINS}; "
                   "suggest-poses uses the same)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the table cache")


def _plan_table(args, twin):
    """The transition table paths between poses are planned on (cached)."""
    from armtwin.rl import Grid, build_table

    return build_table(twin, Grid.for_robot(twin.params, args.plan_bins), cache_dir=False if args.no_cache else None)


# --- helpers -----------------------------------------------------------------------------------
def _backend(args, ps, scene):
    from armtwin.bridge import open_backend

    if args.imitation and args.backend != "hebi":
        raise ArmtwinError(f"--imitation only applies to --backend hebi; got --backend {args.backend}")
    if args.backend == "sim":
        true_ps = apply_overrides(ps, args.true_set) if args.true_set else ps
        return open_backend("sim", ps, true_ps=true_ps, scene=scene, feedback_noise=args.feedback_noise,
                            tcp_noise=args.tcp_noise, latency_s=args.latency, seed=args.seed,
                            realtime=not args.fast, motion=getattr(args, "motion", None))
    if args.true_set:
        raise ArmtwinError("--true-set only applies to --backend sim")
    if args.backend == "hebi":
        names = [n.strip() for n in args.names.split(",") if n.strip()]
        if len(names) != 3:
            raise ArmtwinError(f"--names needs three module names base to tip; got {args.names!r}")
        return open_backend("hebi", ps, family=args.family, names=names, imitation=args.imitation)
    return open_backend("makeblock", ps, port=args.port)


def _view(ps, scene):
    from armtwin.view import TwinView   # a missing viser is an ArmtwinError naming the extra

    return TwinView(ps, scene)


def _view_feed(view):
    """An on_sample callback that streams samples to the view (never blocks): the arm, its
    collision state, the bridge's status and a ghost of the last commanded target."""

    def on_sample(s):
        view.set_q([s["q1"], s["q2"], s["q3"]], s["collision"])
        view.set_status(f"seq {s['seq']}  age {max(s['age'], 0.0) * 1e3:.1f} ms  {','.join(s['flags']) or 'ok'}")
        if "q_cmd" in s:
            view.set_ghost(s["q_cmd"])

    return on_sample


def _status_printer():
    tty = sys.stderr.isatty()

    def show(text):
        out = getattr(sys.stderr, "raw", sys.stderr)      # the status line's own codes, the device's text escaped
        out.write(("\r" + shown(text[:150]) + "\x1b[K") if tty else shown(text) + "\n")
        out.flush()

    return show


# --- commands ----------------------------------------------------------------------------------
def cmd_mirror(args) -> int:
    from armtwin.bridge import mirror
    from armtwin.twin import Twin

    check_output(args, args.log, what="log", stream=True)
    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    view = _view(ps, scene) if args.view else None
    backend = _backend(args, ps, scene)
    status = None if args.quiet else _status_printer()
    on_sample = _view_feed(view) if view is not None else None
    stats = None
    try:
        with Twin(ps, scene) as twin, backend:
            try:
                stats = mirror(backend, twin, rate_hz=args.rate, duration_s=args.duration, log_path=args.log,
                               on_sample=on_sample, status=status, log_truncate=args.force)
            except KeyboardInterrupt as exc:
                # Ctrl-C, SIGTERM or SIGHUP: mirror() already stopped the arm and closed the log
                sys.stderr.write(f"\narmtwin: {'interrupted' if interrupted_status(exc) == 130 else 'terminated'}; "
                                 "arm stopped, log closed\n")
                return interrupted_status(exc)
    finally:
        if view is not None:
            view.close()
    s = stats.summary()
    if status is not None and sys.stderr.isatty():
        sys.stderr.write("\n")
    print(f"mirrored {s['samples']} samples in {s['duration_s']:.2f} s ({s['rate_hz']:.1f} Hz); "
          f"invalid {s['invalid']}, overruns {s['overruns']}, log drops {s['dropped']}; "
          f"cycle p50 {s['cycle_p50_ms']:.3f} ms, p99 {s['cycle_p99_ms']:.3f} ms")
    return 0


def cmd_measure(args) -> int:
    from armtwin.twin import Twin
    from armtwin.workflows.measure_campaign import read_poses, run_campaign, tcp_source_for, typed_poses

    tcp_file = args.tcp if args.tcp not in (None, "sim", "prompt", "-") else None
    # an existing file is continued (resumed), but never one of the inputs
    check_output(args, args.output, args.poses, tcp_file, what="measurement file", force=True)
    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    poses = read_poses(args.poses) if args.poses else typed_poses()
    backend = _backend(args, ps, scene)

    def on_row(i, q, xyz):
        print(f"pose {i + 1}/{len(poses)}: q={fmt_vec(q)}  tcp={fmt_vec(xyz)} m", flush=True)

    with Twin(ps, scene) as twin:
        table = None if args.manual else _plan_table(args, twin)
        result = run_campaign(backend, twin, poses, args.output, manual=args.manual, settle_tol=args.settle_tol,
                              table=table,
                              tcp_source=lambda done: tcp_source_for(args.tcp, args.backend, backend, done),
                              on_row=on_row, log=lambda text: sys.stderr.write(text + "\n"))
    if result["new"] == 0 and result["done"] >= len(poses):
        print(f"{shown(args.output)} already holds {result['done']} rows for {len(poses)} poses; nothing to do")
    else:
        print(f"wrote {result['new']} rows to {shown(args.output)} ({result['total']} in total)")
    return 0


def cmd_execute(args) -> int:
    from armtwin.bridge import SafeArm, execute_path
    from armtwin.bridge.log import SampleLog
    from armtwin.bridge.mirroring import Sampler
    from armtwin.twin import Twin

    from armtwin.workflows.rollout import load_path

    require_file(args.policy, "policy file")
    check_output(args, args.log, args.policy, what="log", stream=True)
    loaded = load_path(args.policy, args.start)
    path_q, stored_robot, stored_scene, goal = loaded.path_q, loaded.robot, loaded.scene, loaded.goal
    robot = args.robot or stored_robot
    if robot is None:
        raise ArmtwinError(f"{args.policy} names no robot; pass --robot ROBOT")
    ps = load_robot(robot, overrides=args.set)
    if path_q.ndim != 2 or path_q.shape[1] != 3 or len(path_q) == 0:
        raise ArmtwinError(f"path_q must have shape (N, 3); got {path_q.shape}")
    for i, q in enumerate(path_q):
        ps.check_q(q, f"path point {i + 1}")
    if args.goal:
        goal = np.asarray(args.goal, dtype=float)
    scene = stored_scene if stored_scene is not None and args.scene == "default" else scene_from_args(args, ps)
    if loaded.gripper:
        return _execute_task(args, ps, scene, loaded, goal)
    backend = _backend(args, ps, scene)
    log = SampleLog(args.log, truncate=args.force) if args.log else None
    view = _view(ps, scene) if args.view else None
    if view is not None and goal is not None:
        view.add_point("goal", goal, 0.0)
    try:
        with Twin(ps, scene) as twin, backend:
            view_twin = Twin(ps, scene)          # mirroring must not disturb the safety twin
            try:
                sampler = Sampler(view_twin, log=log, on_sample=_view_feed(view) if view is not None else None)
                arm = SafeArm(backend, twin)
                measure_tcp = backend.measure_tcp if args.backend == "sim" else None
                report = execute_path(arm, path_q, settle_tol=args.settle_tol, measure_tcp=measure_tcp,
                                      on_sample=lambda s, q: sampler(s, age=s.age(backend.clock()), q_cmd=q))
            finally:
                view_twin.close()
    finally:
        if log is not None:
            log.close()
        if view is not None:
            view.close()
    print(f"executed {len(path_q)} path points in {report.duration_s:.2f} s ({report.cycles} cycles)")
    print(f"final joints   {fmt_vec(report.final_q)}   planned {fmt_vec(report.planned_q)}")
    print(f"final TCP twin {fmt_vec(report.final_tcp_twin)} m   planned {fmt_vec(report.planned_tcp)} m   "
          f"error {report.tcp_error * 1000:.1f} mm")
    if report.measured_tcp is not None and report.measured_tcp_error is not None:
        print(f"measured TCP   {fmt_vec(report.measured_tcp)} m   error to plan {report.measured_tcp_error * 1000:.1f} mm")
    if goal is not None:
        got = report.measured_tcp if report.measured_tcp is not None else report.final_tcp_twin
        print(f"distance to goal {np.linalg.norm(got - goal) * 1000:.1f} mm")
    print(f"tracking error max {fmt_vec(report.max_tracking_error)}  rms {fmt_vec(report.rms_tracking_error)}")
    return 0


def _execute_task(args, ps, scene, loaded, goal) -> int:
    """A task file from ``pick-place -o``: the path with its gripper actions, on the arm."""
    from armtwin.bridge.log import SampleLog
    from armtwin.bridge.mirroring import Sampler
    from armtwin.twin import Twin

    from .arm_task import run_on_arm

    log = SampleLog(args.log, truncate=args.force) if args.log else None
    view = _view(ps, scene) if args.view else None
    if view is not None:
        for name, xyz in (("pick", loaded.pick), ("place", loaded.place)):
            if xyz is not None:
                view.add_point(name, xyz, 0.0)
    feeding = log is not None or view is not None
    log_twin = Twin(ps, scene) if feeding else None     # mirroring must not disturb the safety twin
    try:
        sampler = None if log_twin is None else \
            Sampler(log_twin, log=log, on_sample=_view_feed(view) if view is not None else None)
        r = run_on_arm(args, ps, scene, loaded.path_q, loaded.gripper, held_radius=loaded.held_radius,
                       pick=loaded.pick, place=loaded.place, sampler=sampler)
    finally:
        if log is not None:
            log.close()
        if log_twin is not None:
            log_twin.close()
        if view is not None:
            view.close()
    print(f"executed {len(loaded.path_q)} path points and {len(r['gripper'])} gripper actions in {r['seconds']:.2f} s")
    for e in r["gripper"]:
        print(f"gripper {e['action']:5s} at {e['t']:.2f} s: {e['state']}, TCP {fmt_vec(e['tcp'])} m")
    if r["pick_error_m"] is not None and r["place_error_m"] is not None:
        print(f"grasp {1000 * r['pick_error_m']:.1f} mm from the pick point, release {1000 * r['place_error_m']:.1f} mm "
              "from the place point")
    elif goal is not None and r["gripper"]:
        print(f"distance to goal {np.linalg.norm(np.asarray(r['gripper'][-1]['tcp']) - goal) * 1000:.1f} mm")
    return 0 if r["ok"] else 1


#: for the other command groups (pick-place on an arm)
add_backend_args, backend_from_args = _add_backend_args, _backend
