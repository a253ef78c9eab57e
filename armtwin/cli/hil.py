"""``armtwin mirror | measure | execute | rehome``: the hardware-in-the-loop commands (armtwin.bridge)."""
from __future__ import annotations

import sys

import numpy as np

from armtwin.cli.correct import (MirrorCorrection, add_correct_args, check_correct_args, execute_correcting,
                                 sim_options)
from armtwin.cli.common import (_Number, add_force_arg, add_json_arg, add_q_arg, add_robot_args, add_scene_arg,
                                check_output, coordinate, interrupted_status, json_report,
                                port_int, positive_float, positive_int, print_json, require_file,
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
    p.add_argument("--backend", choices=("sim", "hebi", "makeblock", "replay"), default="sim",
                   help="the arm: sim (a simulated true robot), hebi (hebi-py), makeblock (serial) or replay (a "
                   "recorded run, --log FILE)")
    p.add_argument("--port", metavar="DEV", help="serial port of the makeblock board (e.g. /dev/ttyUSB0)")
    p.add_argument("--true-set", dest="true_set", action="append", default=[], metavar="NAME=VALUE",
                   help="sim: make the true robot differ from ROBOT, e.g. l3=0.27 (repeatable; a parameter set)")
    p.add_argument("--true-urdf", dest="true_urdf", metavar="REAL.urdf",
                   help="sim: the true arm is this URDF (the same chain as ROBOT's, its origins may differ: a "
                   "URDF robot's 'real' arm)")
    p.add_argument("--feedback-noise", type=FEEDBACK_NOISE, default=0.0, metavar="RAD",
                   help="sim: joint feedback noise (std)")
    p.add_argument("--tcp-noise", type=TCP_NOISE, default=0.001, metavar="M",
                   help="sim: TCP measurement noise (std)")
    p.add_argument("--latency", type=LATENCY, default=0.0, metavar="S", help="sim: feedback latency (0..10 s)")
    p.add_argument("--seed", type=seed_int, default=None, help="sim: random seed (>= 0)")
    add_q_arg(p, "--start", what="sim: the joint state the simulated arm stands in when it connects (every plan "
              "starts where the arm stands)", default_text="the home pose")
    p.add_argument("--fast", action="store_true",
                   help="sim: virtual clock (faster than real time); replay: every recorded sample once, at once")
    p.add_argument("--joint-topic", default="/joint_states", metavar="TOPIC",
                   help="replay: the sensor_msgs/msg/JointState topic of an MCAP file or bag (default /joint_states)")
    p.add_argument("--family", default="Arm", help="hebi: module family (default Arm)")
    p.add_argument("--names", default=None,
                   help="hebi: module names base to tip, comma separated, one per joint (default for a "
                   "three-joint robot: J1_base,J2_shoulder,J3_elbow)")
    p.add_argument("--imitation", action="store_true",
                   help="hebi: hebi-py's offline imitation group instead of modules on the LAN (its joints "
                   "follow the commands at once; try the HEBI path without an arm)")


def add_stream_args(p, *, output: bool = True, live: bool = True) -> None:
    """Where the samples go: ``-o/--output FILE`` (repeatable; .csv, .jsonl or .mcap by the
    extension), ``--log FILE`` (the same, or with ``--backend replay`` the recording to replay) and
    ``--foxglove [PORT]`` (a live Foxglove WebSocket server on 127.0.0.1)."""
    if output:
        p.add_argument("-o", "--output", dest="outputs", action="append", default=[], metavar="FILE",
                       help="write every sample to FILE: .csv, .jsonl (line-delimited JSON) or .mcap (Foxglove, ROS 2 "
                       "tools; armtwin[ros]); repeatable (-o run.csv -o run.mcap)")
    p.add_argument("--log", action="append", default=[], metavar="FILE",
                   help="with --backend replay: the recorded run to replay (an armtwin .csv/.jsonl/.mcap log or a ROS 2 "
                   "bag); otherwise a sample log like -o (repeatable)")
    if live:
        p.add_argument("--foxglove", nargs="?", const=8765, default=None, type=port_int, metavar="PORT",
                       help="serve the stream live to Foxglove on ws://127.0.0.1:PORT (default 8765; 0 = any free "
                       "port; armtwin[ros])")


def stream_outputs(args) -> list[str]:
    """The sample outputs of a command: ``-o`` and, unless the backend replays it, ``--log``."""
    logs = [] if getattr(args, "backend", None) == "replay" else list(getattr(args, "log", None) or [])
    return list(getattr(args, "outputs", None) or []) + logs


def check_stream_outputs(args, *inputs) -> list[str]:
    """Check every output before any work (an existing file only with --force; never an input)."""
    from armtwin.bridge.sinks import sink_format

    outs = stream_outputs(args)
    recording = _recording(args) if getattr(args, "backend", None) == "replay" else None
    for path in outs:
        fmt = sink_format(path)
        check_output(args, path, *inputs, recording, what="MCAP file" if fmt == "mcap" else "log",
                     stream=fmt != "mcap")
    return outs


def _recording(args) -> str:
    logs = list(getattr(args, "log", None) or [])
    if len(logs) != 1:
        raise ArmtwinError(f"--backend replay needs one recording: --log FILE (an armtwin .csv/.jsonl/.mcap log or a "
                           f"ROS 2 bag); got {len(logs)}")
    return logs[0]


def stream_bus(args, view=None):
    """The bus of a command's outputs (checked by :func:`check_stream_outputs`), its live server
    and its view."""
    from armtwin.bridge.feed import stream_bus as make

    bus = make(stream_outputs(args), truncate=bool(getattr(args, "force", False)),
               foxglove_port=getattr(args, "foxglove", None),
               announce=lambda url: sys.stderr.write(f"foxglove: {url} (in Foxglove: Open connection -> Foxglove "
                                                     "WebSocket)\n"))
    if view is not None:
        bus.subscribe(_view_feed(view), inline=True, name="view")
    return bus


def register(sub) -> None:
    p = sub.add_parser("mirror", help="mirror a real (or simulated) arm onto the twin, logging every sample")
    add_robot_args(p)
    add_scene_arg(p)
    _add_backend_args(p)
    p.add_argument("--rate", type=RATE, default=100.0, metavar="HZ", help="loop rate, 0.01..10000 (default 100)")
    add_stream_args(p)
    add_force_arg(p, "an existing log (it is started afresh)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--view", action="store_true", help="open a live 3D view (needs armtwin[view])")
    _add_view_port(p)
    p.add_argument("--quiet", action="store_true", help="no live status line")
    add_json_arg(p, "the summary")
    p.add_argument("--motion", choices=("sweep", "none"), default="sweep",
                   help="sim: what the simulated arm does while nothing commands it: sweep (a scripted, "
                   "collision-free swing about home; the default) or none (hold still)")
    add_correct_args(p, refill=False)
    p.set_defaults(func=cmd_mirror)

    p = sub.add_parser("measure", help="capture TCP measurements at poses for identification (resumable)")
    add_robot_args(p)
    add_scene_arg(p)
    _add_backend_args(p)
    p.add_argument("-o", "--output", dest="outputs", action="append", required=True, metavar="FILE",
                   help="the measurement file (.csv: appended, never truncated); more -o (.mcap, .jsonl) record "
                   "the motions and the measurements as a stream")
    add_stream_args(p, output=False)
    add_force_arg(p, "an existing stream output (.mcap, .jsonl; the measurement CSV is always continued)")
    p.add_argument("--poses", metavar="CSV",
                   help="poses, one joint state per line, with a header of the robot's joint names or none (e.g. "
                   "from suggest-poses); default: typed")
    p.add_argument("--tcp", default=None, metavar="SOURCE",
                   help="where TCP positions come from: 'sim' (default with --backend sim), 'prompt' (typed), "
                        "a file of x,y,z lines, or '-' (lines on stdin)")
    p.add_argument("--manual", action="store_true", help="the operator moves the arm by hand to each pose")
    p.add_argument("--settle-tol", type=positive_float, default=0.005, metavar="RAD", help="settling tolerance")
    _add_plan_args(p)
    add_json_arg(p, "the summary (the per-pose lines go to stderr)")
    p.set_defaults(func=cmd_measure)

    p = sub.add_parser("execute", help="run a planned path on the arm through the safety layer")
    p.add_argument("policy", metavar="POLICY.npz",
                   help="a policy file from 'armtwin train' (rolled out from where the arm stands), a task file "
                   "from 'armtwin pick-place -o' (the path with its gripper actions), or an .npz with a joint path "
                   "'path_q' (N, nq) and the robot; a path is joined from where the arm stands (a segment proven "
                   "free, or a path planned on the twin's table)")
    p.add_argument("--robot", metavar="ROBOT", help="parameter set (default: the one stored in the file)")
    add_robot_args(p, positional=False)
    add_scene_arg(p)
    _add_backend_args(p)
    p.add_argument("--goal", nargs=3, type=coordinate, metavar=("X", "Y", "Z"),
                   help="goal TCP (m) to report the final distance to")
    from .arm_task import add_gripper_arg

    add_gripper_arg(p)
    add_stream_args(p)
    add_force_arg(p, "an existing log (it is started afresh)")
    p.add_argument("--settle-tol", type=positive_float, default=0.01, metavar="RAD", help="settling tolerance")
    _add_plan_args(p)
    p.add_argument("--view", action="store_true",
                   help="follow the arm in the live 3D view, with a ghost of the commanded target (armtwin[view])")
    _add_view_port(p)
    add_json_arg(p, "the outcome (final joints, TCP, errors, faults)")
    add_correct_args(p)
    p.set_defaults(func=cmd_execute)

    from .rehome import register_rehome

    register_rehome(sub)


def _add_plan_args(p) -> None:
    p.add_argument("--plan-bins", type=positive_int, default=PLAN_BINS, metavar="N",
                   help=f"grid bins per joint of the table the arm's paths are planned on (default {PLAN_BINS}; "
                   "suggest-poses uses the same)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the table cache")


def _plan_table(args, twin):
    """The transition table paths between poses are planned on (cached); None where the fast
    table fill cannot model the arm (the arm then moves on straight joint lines the twin checks)."""
    from armtwin.rl import Grid, build_table
    from armtwin.rl.table import fast_fill_applies

    if not fast_fill_applies(twin):
        sys.stderr.write(f"armtwin: note: {twin.params.name} moves between the poses on straight joint lines, each "
                         "checked in the twin first (planned paths need a table the fast fill builds)\n")
        return None
    return build_table(twin, Grid.for_robot(twin.params, args.plan_bins), cache_dir=False if args.no_cache else None)


# --- helpers -----------------------------------------------------------------------------------
def _backend(args, ps, scene):
    from armtwin.bridge import open_backend

    if args.imitation and args.backend != "hebi":
        raise ArmtwinError(f"--imitation only applies to --backend hebi; got --backend {args.backend}")
    true_urdf = getattr(args, "true_urdf", None)
    if args.backend == "replay":
        if args.true_set or true_urdf:
            raise ArmtwinError(f"{'--true-set' if args.true_set else '--true-urdf'} only applies to --backend sim")
        return open_backend("replay", ps, log=_recording(args), topic=args.joint_topic, realtime=not args.fast)
    if args.backend == "sim":
        if true_urdf and args.true_set:
            raise ArmtwinError("--true-urdf and --true-set both describe the true arm; expected one of them")
        if true_urdf:
            require_file(true_urdf, "--true-urdf file")
            model = ps.model()
            true_ps = load_robot(true_urdf, base=model.base, tip=model.tip)
        else:
            true_ps = apply_overrides(ps, args.true_set) if args.true_set else ps
        start = None if args.start is None else true_ps.check_q(args.start, what="--start")
        return open_backend("sim", ps, true_ps=true_ps, scene=scene, feedback_noise=args.feedback_noise,
                            tcp_noise=args.tcp_noise, latency_s=args.latency, seed=args.seed,
                            realtime=not args.fast, motion=getattr(args, "motion", None), initial_q=start,
                            **sim_options(args))
    if args.true_set or true_urdf:
        raise ArmtwinError(f"{'--true-set' if args.true_set else '--true-urdf'} only applies to --backend sim")
    if args.start is not None:
        raise ArmtwinError("--start places the simulated arm (--backend sim); a real arm starts where it stands")
    if args.backend == "hebi":
        if args.names is None and ps.nq != 3:
            raise ArmtwinError(f"--names needs {ps.nq} HEBI module names base to tip, one per joint of {ps.name} "
                               f"({', '.join(ps.joint_names)})")
        names = None if args.names is None else [n.strip() for n in args.names.split(",") if n.strip()]
        if names is not None and len(names) != ps.nq:
            raise ArmtwinError(f"--names needs {ps.nq} module names base to tip (one per joint: "
                               f"{', '.join(ps.joint_names)}); got {args.names!r}")
        return open_backend("hebi", ps, family=args.family, names=names, imitation=args.imitation)
    return open_backend("makeblock", ps, port=args.port)


def _add_view_port(p) -> None:
    p.add_argument("--view-port", type=port_int, default=0, metavar="N",
                   help="with --view: the view's TCP port on 127.0.0.1 (default 0: a free one; --port is the "
                   "serial device)")


def _view(ps, scene, port: int = 0):
    from armtwin.view import TwinView   # a missing viser is an ArmtwinError naming the extra

    return TwinView(ps, scene, port=port)


def check_arm(backend, what: str, timeout_s: float = 3.0) -> None:
    """Connect ``backend`` and read one valid joint sample before any planning: a wrong port, an
    arm that is off or a board without firmware is one error in seconds, not after a table fill."""
    import time

    if not backend.connected:
        backend.connect()
    deadline = time.monotonic() + timeout_s
    while True:
        state = backend.read()
        if state.valid:
            return
        if time.monotonic() > deadline:
            raise ArmtwinError(f"the arm ({what}) gave no valid joint feedback within {timeout_s:g} s of connecting; "
                               "expected a powered arm on the given port or names")
        backend.sleep(0.01)


def _view_feed(view):
    """An on_sample callback that streams samples to the view (never blocks): the arm, its
    collision state, the bridge's status and a ghost of the last commanded target."""

    def on_sample(s):
        if not hasattr(s, "q"):              # an observation
            return
        view.set_q(s.q, s.collision)
        view.set_status(f"seq {s.seq}  age {max(s.age, 0.0) * 1e3:.1f} ms  {','.join(s.flags) or 'ok'}")
        if s.q_cmd is not None:
            view.set_ghost(s.q_cmd)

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

    check_stream_outputs(args)
    check_correct_args(args)
    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    view = _view(ps, scene, args.view_port) if args.view else None
    backend = _backend(args, ps, scene)
    status = None if args.quiet or args.json else _status_printer()
    stats = None
    try:
        bus = stream_bus(args, view)
        with Twin(ps, scene) as twin, backend, MirrorCorrection(args, ps, scene, backend, twin, bus, status, view) as mc:
            try:       # with --correct the loop's twin swaps itself (mc.twin) and on_cycle feeds the estimate
                stats = mirror(backend, mc.twin, rate_hz=args.rate, duration_s=args.duration, bus=bus,
                               status=mc.status, on_cycle=mc.on_cycle)
            except KeyboardInterrupt as exc:
                # Ctrl-C, SIGTERM or SIGHUP: mirror() already stopped the arm and closed the log
                sys.stderr.write(f"\narmtwin: {'interrupted' if interrupted_status(exc) == 130 else 'terminated'}; "
                                 "arm stopped, log closed\n")
                return interrupted_status(exc)
    finally:
        if view is not None:
            view.close()
    s = dict(stats.summary(), **mc.summary())
    if status is not None and sys.stderr.isatty():
        sys.stderr.write("\n")
    if args.json:
        print_json(json_report("mirror", ps, backend=args.backend, outputs=stream_outputs(args), **s))
        return 0
    print(f"mirrored {s['samples']} samples in {s['duration_s']:.2f} s ({s['rate_hz']:.1f} Hz); "
          f"invalid {s['invalid']}, overruns {s['overruns']}, log drops {s['dropped']}; "
          f"cycle p50 {s['cycle_p50_ms']:.3f} ms, p99 {s['cycle_p99_ms']:.3f} ms")
    _print_collisions(stats)
    mc.print_summary()
    return 0


def _print_collisions(stats) -> None:
    """The twin's verdict over the run: where each collision began (recorded stamps on a replay)."""
    from armtwin.bridge.stream import utc_text

    if not stats.collisions:
        print("twin verdict: no collision")
        return
    print(f"twin verdict: {stats.collisions} samples in collision, {len(stats.collision_onsets)} collisions")
    for s in stats.collision_onsets[:20]:
        pairs = ", ".join(f"{a}-{b}" for a, b in s.contacts) or "?"
        print(f"  collision at {utc_text(s.t)} (t={s.t:.6f}, seq {s.seq}): {pairs} at q={fmt_vec(s.q)}")
    if len(stats.collision_onsets) > 20:
        print(f"  ... and {len(stats.collision_onsets) - 20} more")


def cmd_measure(args) -> int:
    from armtwin.twin import Twin
    from armtwin.workflows.measure_campaign import read_poses, run_campaign, tcp_source_for, typed_poses

    if args.backend == "replay":
        raise ArmtwinError("measure moves the arm; a replayed recording cannot be commanded (use identify ROBOT "
                           "FILE --tcp-topic TOPIC to take the poses of a recording)")
    tables = [o for o in args.outputs if not o.lower().endswith((".mcap", ".jsonl", ".json", ".ndjson"))]
    if len(tables) != 1:
        raise ArmtwinError(f"measure writes one measurement CSV (-o FILE.csv); got {len(tables)} of them "
                           "(record the stream besides it with -o FILE.mcap or -o FILE.jsonl)")
    output = tables[0]
    args.outputs = [o for o in args.outputs if o is not output]
    tcp_file = args.tcp if args.tcp not in (None, "sim", "prompt", "-") else None
    # an existing file is continued (resumed), but never one of the inputs
    check_output(args, output, args.poses, tcp_file, what="measurement file", force=True)
    streams = check_stream_outputs(args, args.poses, tcp_file, output)
    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    poses = read_poses(args.poses, ps) if args.poses else typed_poses(ps)
    backend = _backend(args, ps, scene)

    def on_row(i, q, xyz):
        print(f"pose {i + 1}/{len(poses)}: q={fmt_vec(q)}  tcp={fmt_vec(xyz)} m", flush=True,
              file=sys.stderr if args.json else sys.stdout)

    if args.backend != "sim" and not args.manual:
        check_arm(backend, args.backend)          # before the table: a wrong port fails at once
    with Twin(ps, scene) as twin:
        table = None if args.manual else _plan_table(args, twin)
        feed = _feed(args, ps, scene, backend, "measure") if streams or args.foxglove is not None else None
        try:
            result = run_campaign(backend, twin, poses, output, manual=args.manual, settle_tol=args.settle_tol,
                                  table=table,
                                  tcp_source=lambda done: tcp_source_for(args.tcp, args.backend, backend, done),
                                  on_row=on_row, log=lambda text: sys.stderr.write(text + "\n"), feed=feed)
        finally:
            if feed is not None:
                feed.close()
                feed.sampler.twin.close()
    if args.json:
        print_json(json_report("measure", ps, backend=args.backend, output=output, streams=streams, poses=len(poses),
                               rows_before=result["done"], rows_new=result["new"], rows_total=result["total"]))
        return 0
    if result["new"] == 0 and result["done"] >= len(poses):
        print(f"{shown(output)} already holds {result['done']} rows for {len(poses)} poses; nothing to do")
    else:
        print(f"wrote {result['new']} rows to {shown(output)} ({result['total']} in total)")
    for path in streams:
        print(f"wrote {shown(path)}")
    return 0


def _feed(args, ps, scene, backend, command: str, view=None):
    """A :class:`~armtwin.bridge.feed.StreamFeed` of the command's outputs on a twin of its own."""
    from armtwin.bridge.feed import StreamFeed
    from armtwin.twin import Twin

    twin = Twin(ps, scene)           # mirroring must not disturb the safety twin
    try:
        return StreamFeed(stream_bus(args, view), twin, backend, command)
    except BaseException:
        twin.close()
        raise


def cmd_execute(args) -> int:
    from armtwin.bridge import BridgeFault, SafeArm, execute_path
    from armtwin.twin import Twin

    from armtwin.workflows.rollout import load_path

    require_file(args.policy, "policy file")
    if args.backend == "replay":
        raise ArmtwinError("execute commands the arm; a replayed recording cannot be commanded (mirror replays it)")
    check_stream_outputs(args, args.policy)
    loaded = load_path(args.policy)
    path_q, stored_robot, stored_scene, goal = loaded.path_q, loaded.robot, loaded.scene, loaded.goal
    robot = args.robot or stored_robot
    if robot is None:
        raise ArmtwinError(f"{args.policy} names no robot; pass --robot ROBOT")
    if isinstance(robot, str):
        ps = load_robot(robot, overrides=args.set, base=args.base, tip=args.tip)
    else:
        ps = load_robot(robot, overrides=args.set) if args.set else robot
    if path_q.ndim != 2 or path_q.shape[1] != ps.nq or len(path_q) == 0:
        raise ArmtwinError(f"path_q must have shape (N, {ps.nq}) for {ps.name} ({', '.join(ps.joint_names)}); "
                           f"got {path_q.shape}")
    for i, q in enumerate(path_q):
        ps.check_q(q, f"path point {i + 1}")
    if args.goal:
        goal = np.asarray(args.goal, dtype=float)
    scene = stored_scene if stored_scene is not None and args.scene == "default" else scene_from_args(args, ps)
    check_correct_args(args)
    if args.correct:               # the plan follows the twin as it corrects itself
        return execute_correcting(args, ps, scene, loaded, goal)
    if loaded.gripper:
        return _execute_task(args, ps, scene, loaded, goal)
    backend = _backend(args, ps, scene)
    view = _view(ps, scene, args.view_port) if args.view else None
    if view is not None and goal is not None:
        view.add_point("goal", goal, 0.0)
    feed = None
    try:
        with Twin(ps, scene) as twin, backend:
            feed = _feed(args, ps, scene, backend, "execute", view)
            arm = SafeArm(backend, twin)
            path_q = _from_arm(args, twin, arm, loaded)
            measure_tcp = backend.measure_tcp if args.backend == "sim" else None
            try:
                report = execute_path(arm, path_q, settle_tol=args.settle_tol, measure_tcp=measure_tcp,
                                      on_sample=feed.on_state)
            except BridgeFault as exc:
                if args.json:       # a script still gets one object: what stopped the arm, and where
                    last = arm.last
                    print_json(json_report("execute", ps, backend=args.backend, ok=False, path_points=len(path_q),
                                           fault=exc.kind, error=str(exc), faults=list(arm.stats.faults),
                                           final_q=None if last is None else last.q,
                                           max_tracking_error=arm.stats.max_tracking_error))
                raise
            if report.measured_tcp is not None:
                feed.observe(report.final_q, report.measured_tcp)
    finally:
        if feed is not None:
            feed.close()
            feed.sampler.twin.close()
        if view is not None:
            view.close()
    if args.json:
        got = report.measured_tcp if report.measured_tcp is not None else report.final_tcp_twin
        print_json(json_report(
            "execute", ps, backend=args.backend, ok=True, path_points=len(path_q), duration_s=report.duration_s,
            cycles=report.cycles, final_q=report.final_q, planned_q=report.planned_q,
            final_tcp_twin_m=report.final_tcp_twin, planned_tcp_m=report.planned_tcp, tcp_error_m=report.tcp_error,
            measured_tcp_m=report.measured_tcp, measured_tcp_error_m=report.measured_tcp_error,
            goal_m=goal, goal_distance_m=None if goal is None else float(np.linalg.norm(got - goal)),
            max_tracking_error=report.max_tracking_error, rms_tracking_error=report.rms_tracking_error,
            fault=None, faults=list(arm.stats.faults)))
        return 0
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


def _from_arm(args, twin, arm, loaded) -> np.ndarray:
    """The path to execute from where the arm stands: a policy rolled out from there, any other
    path joined from there (:func:`armtwin.workflows.travel.path_from`)."""
    from armtwin.rl.pickplace import segment_checker
    from armtwin.workflows.rollout import rollout_from
    from armtwin.workflows.travel import arm_q, path_from

    q_arm = arm_q(arm)
    if loaded.lattice is not None:          # a lattice plan: joined on its lattice, as 'run' joins it
        from armtwin.workflows.plan_any import join_path

        return join_path(twin, q_arm, loaded.path_q, loaded.lattice.lattice)[0]
    if loaded.policy is not None:
        q0 = np.clip(q_arm, twin.params.lower, twin.params.upper)
        return rollout_from(loaded.policy, q0, segment_collides=segment_checker(twin)).path_q
    path_q, _ = path_from(twin, q_arm, loaded.path_q, bins=args.plan_bins, cache_dir=False if args.no_cache else None)
    return path_q


def _execute_task(args, ps, scene, loaded, goal) -> int:
    """A task file from ``pick-place -o``: the path with its gripper actions, on the arm."""
    from .arm_task import run_on_arm

    view = _view(ps, scene, args.view_port) if args.view else None
    if view is not None:
        for name, xyz in (("pick", loaded.pick), ("place", loaded.place)):
            if xyz is not None:
                view.add_point(name, xyz, 0.0)
    try:
        r = run_on_arm(args, ps, scene, loaded.path_q, loaded.gripper, held_radius=loaded.held_radius,
                       pick=loaded.pick, place=loaded.place, view=view, command="execute", bins=args.plan_bins)
    finally:
        if view is not None:
            view.close()
    if args.json:
        print_json(json_report("execute", ps, path_points=len(loaded.path_q) + r.get("lead_in_points", 0), fault=None,
                               **r))
        return 0 if r["ok"] else 1
    if r.get("lead_in_points"):
        print(f"the arm stood off the path's start: joined it with {r['lead_in_points']} path points planned from "
              "where it stood")
    print(f"executed {len(loaded.path_q) + r.get('lead_in_points', 0)} path points and {len(r['gripper'])} gripper "
          f"actions in {r['seconds']:.2f} s")
    for e in r["gripper"]:
        print(f"gripper {e['action']:5s} at {e['t']:.2f} s: {e['state']}, TCP {fmt_vec(e['tcp'])} m")
    if r["pick_error_m"] is not None and r["place_error_m"] is not None:
        print(f"grasp {1000 * r['pick_error_m']:.1f} mm from the pick point, release {1000 * r['place_error_m']:.1f} mm "
              "from the place point")
    elif goal is not None and r["gripper"]:
        print(f"distance to goal {np.linalg.norm(np.asarray(r['gripper'][-1]['tcp']) - goal) * 1000:.1f} mm")
    return 0 if r["ok"] else 1


#: for the other command groups (pick-place on an arm)
add_backend_args, backend_from_args, stream_feed = _add_backend_args, _backend, _feed
