"""Identification commands: ``identify``, ``suggest-poses``, ``explain``."""

from __future__ import annotations

import io
import os
import sys

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write
from armtwin.text import shown

from .common import (add_command, add_force_arg, add_json_arg, check_grid_cost, check_output, coordinate, int_range, json_report, nonnegative_float, positive_int, print_json, require_file,
                     robot_from_args, scene_from_args, seed_int)


def register(sub) -> None:
    p = add_command(
        sub, "identify", cmd_identify, "recover link lengths from measured poses",
        "Identify the robot's lengths from a measurement CSV (a header of the robot's joint names, or "
        "q1..qn, and x,y,z; optional sx,sy,sz standard deviations in m). Methods: per-point (the paper's "
        "eqs. 5/8, needs --zero-x), lstsq (default; weighted linear least squares with standard errors), "
        "nonlinear (lengths plus joint zero offsets). A URDF robot is calibrated over its joint origins "
        "(lstsq: the origin translations; nonlinear: and the joint offsets), reduced to what TCP positions "
        "can identify (the report says what is held and why); --write-urdf rewrites exactly those origins. "
        "A joint value outside the robot's limits is an error. Nothing is written when the fit fails.")
    p.add_argument("measurements", metavar="MEASUREMENTS",
                   help="measurement CSV file, or a recording (.mcap, a ROS 2 bag folder or .db3) with --tcp-topic")
    p.add_argument("--tcp-topic", metavar="TOPIC",
                   help="recording: the topic of TCP measurements (geometry_msgs PointStamped, PoseStamped, "
                   "PoseWithCovarianceStamped or TransformStamped), e.g. /tracker/pose or /armtwin/tcp_measured")
    p.add_argument("--joint-topic", default="/joint_states", metavar="TOPIC",
                   help="recording: the sensor_msgs/msg/JointState topic (default /joint_states)")
    p.add_argument("--time-tolerance", type=nonnegative_float, default=None, metavar="S",
                   help="recording: how far apart in time a TCP measurement and its joint state may be (default "
                   "0.02 s)")
    p.add_argument("--zero-x", type=coordinate, metavar="METRES",
                   help="TCP_x measured at the all-zero joint state (m)")
    p.add_argument("--method", choices=("per-point", "lstsq", "nonlinear"), default="lstsq",
                   help="identification method (default lstsq)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--write-urdf", metavar="OUT", help="write the URDF with the recovered lengths")
    p.add_argument("--urdf", metavar="FILE",
                   help="URDF to rewrite with --write-urdf (default: the robot's generated URDF)")
    p.add_argument("--write-params", metavar="OUT",
                   help="write the parameter-set TOML with the recovered lengths")
    add_force_arg(p)

    p = add_command(
        sub, "suggest-poses", cmd_suggest_poses, "pick the next poses to measure (D-optimal)",
        "Pick K collision-free joint-grid states the arm can reach from home in the scene (planned on a "
        "transition table, as measure moves between them) that most improve the fit "
        "(greedy D-optimal: maximise det(YᵀY) given the zero-pose row and --given poses) and "
        "write them as a CSV of joint states with the robot's joint names as header. A URDF robot picks "
        "from random candidates reached from home on straight joint lines (as measure moves it), D-optimal "
        "for its identifiable origin parameters.", scene=True)
    p.add_argument("--bins", type=positive_int, default=9, help="grid points per joint (default 9)")
    p.add_argument("-n", dest="k", type=int_range(1, 10_000), required=True, metavar="K",
                   help="number of poses to pick (at most 10000)")
    p.add_argument("--given", metavar="MEAS.csv", help="poses already measured (measurement CSV)")
    p.add_argument("--offsets", action="store_true",
                   help="design for the nonlinear method (lengths plus joint offsets)")
    p.add_argument("--plan-bins", type=positive_int, default=24, metavar="N",
                   help="grid bins of the table that decides which poses the arm can reach from home "
                   "(default 24, as in measure)")
    p.add_argument("--candidates", type=int_range(1, 1_000_000), default=None, metavar="N",
                   help="URDF robot: random candidate poses to pick from (default 2000; instead of a grid)")
    p.add_argument("--seed", type=seed_int, default=0, help="URDF robot: seed of the candidates (default 0)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the table cache")
    p.add_argument("-o", "--output", metavar="FILE", help="output CSV (default: stdout)")
    add_force_arg(p, "an existing output")
    add_json_arg(p, "the poses and where they came from (with -o, the CSV is written too)")

    p = add_command(
        sub, "explain", cmd_explain, "derive the lengths from the learned policy's operation (Table 1)",
        "Run the learned policy in the twin from several start states, sample joint "
        "states and TCP positions during operation, derive the parameters per sample (the paper's "
        "per-point method) and print the paper's Table 1: the twin's lengths and the average "
        "deviation in m and %. With --measurements, use poses measured on the real arm instead.", robot=False)
    p.add_argument("policy", metavar="POLICY.npz", help="policy file (armtwin train)")
    p.add_argument("--samples", type=int_range(1, 100_000), default=10, help="poses to sample (default 10)")
    p.add_argument("--measurements", metavar="CSV", help="measurements taken on the real arm")
    p.add_argument("--zero-x", type=coordinate, metavar="METRES",
                   help="TCP_x at the all-zero pose (default: measured in the twin; required "
                   "with --measurements)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed for the start states (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="OUT.png", help="plot the per-pose residuals (matplotlib)")
    add_force_arg(p)


# --------------------------------------------------------------------------- identify
def _table(res, names) -> str:
    w = 12
    out = io.StringIO()
    out.write(f"{'':<10}" + "".join(f"{k:>{w}}" for k in names) + "\n")
    for i, d in enumerate(res.per_point):
        out.write(f"{'P' + str(i + 1):<10}" + "".join(f"{d[k]:>{w}.4f}" for k in names) + "\n")
    label = "Mean" if res.method == "per-point" else "Fitted"
    out.write(f"{label:<10}" + "".join(f"{res.parameters[k]:>{w}.5f}" for k in names) + "\n")
    if res.std:
        out.write(f"{'Std.err.':<10}" + "".join(
            f"{res.std[k]:>{w}.2e}" if k in res.std else f"{'-':>{w}}" for k in names) + "\n")
    if res.nominal:
        out.write(f"{'Nominal':<10}" + "".join(f"{res.nominal[k]:>{w}.5f}" for k in names) + "\n")
    for k, v in res.offsets.items():
        sd = res.offsets_std.get(k)
        out.write(f"joint offset {k}: {v:+.6f}" + (f" ± {sd:.2e}" if sd is not None else "") + "\n")
    out.write(f"method {res.method}, {res.n_points} poses, residual RMS "
              f"{res.residual_rms_m * 1000:.4f} mm, condition number {res.condition_number:.3g}\n")
    return out.getvalue()


def _measurements(args, ps):
    """The poses to identify from: a measurement CSV, or a recording's TCP topic matched with its
    joint states (the match reported on stderr)."""
    from armtwin.identify import read_measurements

    path = str(args.measurements)
    recording = path.lower().endswith((".mcap", ".db3", ".bag")) or \
        (os.path.isdir(path) and not path.lower().endswith(".csv"))
    if not recording:
        if args.tcp_topic or args.time_tolerance is not None:
            raise ArmtwinError("--tcp-topic and --time-tolerance read a recording (.mcap or a ROS 2 bag); "
                               f"{args.measurements} is a measurement CSV")
        return read_measurements(args.measurements, ps, limits=ps)
    if not args.tcp_topic:
        raise ArmtwinError(f"{args.measurements} is a recording; expected --tcp-topic TOPIC naming its TCP "
                           "measurements (e.g. /armtwin/tcp_measured, /tracker/pose)")
    from armtwin.identify.recording import DEFAULT_TOLERANCE_S, recording_measurements

    tol = DEFAULT_TOLERANCE_S if args.time_tolerance is None else args.time_tolerance
    match = recording_measurements(args.measurements, ps, tcp_topic=args.tcp_topic, joint_topic=args.joint_topic,
                                   tolerance_s=tol)
    sys.stderr.write(f"matched {len(match.measurements)} of {match.total} TCP measurements on {args.tcp_topic} to "
                     f"joint states on {args.joint_topic} within {tol * 1000:g} ms (largest gap "
                     f"{match.max_dt_s * 1000:.2f} ms); {match.unmatched} unmatched\n")
    return match.measurements


def cmd_identify(args) -> int:
    from armtwin.identify import identify
    from armtwin.identify.rewrite import (
        format_changes,
        identified_params,
        urdf_with_lengths,
    )

    # Every output is checked before any work, and written only after the fit succeeded.
    from armtwin.io import check_distinct_outputs

    check_distinct_outputs([("--write-urdf", args.write_urdf), ("--write-params", args.write_params)])
    if args.urdf:
        require_file(args.urdf, "URDF file")
    check_output(args, args.write_urdf, args.urdf, args.measurements, what="URDF")
    check_output(args, args.write_params, args.urdf, args.measurements, what="parameter set")
    from armtwin.urdf import UrdfRobot

    ps = robot_from_args(args)
    if isinstance(ps, UrdfRobot):
        from .ident_chain import cmd_identify_chain

        return cmd_identify_chain(args, ps, lambda: _measurements(args, ps))
    fam = ps.family
    meas = _measurements(args, ps)
    res = identify(fam, meas.q, meas.tcp, zero_x=args.zero_x, sigma=meas.sigma,
                   method=args.method, nominal=ps.lengths, limits=(ps.lower, ps.upper))
    res.robot = ps.name
    urdf_src = args.urdf if args.urdf else ps.urdf()
    fitted = identified_params(ps, res.parameters, offsets=res.offsets, covariance=res.covariance)
    outs = []
    if args.write_urdf:
        xml, changes = urdf_with_lengths(urdf_src, fam, res.parameters, geometry=ps.geometry, name=fitted.name)
        outs.append((args.write_urdf, xml, "URDF"))
    if args.write_params:
        text = fitted.to_toml()
        outs.append((args.write_params, text, "parameter set"))
    if args.json:
        print_json(res.to_json())
    else:
        sys.stdout.write(f"{shown(ps.name)} ({fam.name}) from {shown(meas.path)}\n")
        sys.stdout.write(_table(res, fam.param_names))
    for path, data, what in outs:
        atomic_write(path, data)
        log = sys.stderr if args.json else sys.stdout
        log.write(f"wrote {what} {shown(path)}\n")
        for line in format_changes(ps.lengths, res.parameters):
            log.write(line + "\n")
        if what == "parameter set" and fitted.uncertainty is not None:
            log.write("  [uncertainty] std: " + ", ".join(f"{k} {1000 * v:.3f} mm" for k, v in fitted.uncertainty.std.items())
                      + " (and their covariance)\n")
        if what == "parameter set" and res.offsets:
            log.write("  mapping.offset: " + ", ".join(f"{v:+.5f}" for v in ps.mapping_offset) + " -> "
                      + ", ".join(f"{v:+.5f}" for v in fitted.mapping_offset) + "\n")
    for text in res.warnings:   # why there are no standard errors (none is better than a tiny one); last, so
        sys.stderr.write(f"armtwin: warning: {shown(text)}\n")     # a failed write is its one error line
    return 0


# --------------------------------------------------------------------------- suggest-poses
def cmd_suggest_poses(args) -> int:
    from armtwin.identify import lattice, read_measurements, suggest_poses
    from armtwin.twin import Twin

    if args.bins < 2:
        raise ArmtwinError(f"bins must be >= 2 per joint; got {args.bins}")
    check_output(args, args.output, args.given, what="poses CSV")
    from armtwin.urdf import UrdfRobot

    ps = robot_from_args(args)
    if isinstance(ps, UrdfRobot):
        from .ident_chain import cmd_suggest_chain

        return cmd_suggest_chain(args, ps, scene_from_args(args, ps))
    check_grid_cost(int(args.bins) ** ps.nq, f"--bins {args.bins}", bytes_per_state=64)
    given = read_measurements(args.given, ps, limits=ps).q if args.given else None
    scene = scene_from_args(args, ps)
    Q = lattice(ps.lower, ps.upper, args.bins)
    from armtwin.rl import Grid, build_table
    from armtwin.workflows.travel import poses_reachable

    with Twin(ps, scene) as twin:
        table = build_table(twin, Grid.for_robot(ps, args.plan_bins), cache_dir=False if args.no_cache else None)
        reachable = poses_reachable(table, twin, Q, ps.home)
    cand = Q[reachable]
    if len(cand) == 0:
        raise ArmtwinError(f"no state of the {args.bins}^{ps.nq} grid is collision-free and reachable from home "
                           f"{ps.home.round(4).tolist()}; expected a scene that leaves room for the arm")
    idx = suggest_poses(ps.family, ps.p, cand, args.k, given_q=given, offsets=args.offsets)
    lines = [",".join(ps.joint_names)] + [",".join(f"{v:.9g}" for v in cand[i]) for i in idx]
    text = "\n".join(lines) + "\n"
    if args.output:
        atomic_write(args.output, text)
        sys.stderr.write(f"wrote {len(idx)} poses to {shown(args.output)} (from {len(cand)} "
                         f"collision-free and reachable from home of {len(Q)} grid states)\n")
    if args.json:
        print_json(json_report("suggest-poses", ps, scene=scene.name, output=args.output, poses=cand[idx],
                               tcp_m=ps.tcp(cand[idx]), candidates=len(cand), grid_states=len(Q),
                               offsets=bool(args.offsets), given=0 if given is None else len(given)))
    elif not args.output:
        sys.stdout.write(text)
    return 0


# --------------------------------------------------------------------------- explain
def _risk_line(risk: dict) -> str:
    b, a = risk["before"], risk["after"]

    def part(d, what):
        if not d["std_m"]:
            return f"{what}: the set has no [uncertainty]"
        return f"{d['uncertain']} of {d['states']} {what} (± {1000 * max(d['std_m'].values()):.2g} mm)"

    text = f"uncertain path states (collide in some of {b['samples']} twins drawn from the lengths' uncertainty): "
    text += part(b, "under the trained set")
    return text + ("; the samples fit no lengths" if a is None else "; " + part(a, "after identification"))


def cmd_explain(args) -> int:
    from armtwin.identify import explain, read_measurements
    from armtwin.rl import load_policy

    require_file(args.policy, "policy file")
    check_output(args, args.plot, args.policy, args.measurements, what="plot")
    from armtwin.rl.path_io import is_path_file, load_path_file
    from armtwin.urdf import require_family

    path_file = is_path_file(args.policy)           # a lattice plan: its path's poses
    pol = load_path_file(args.policy) if path_file else load_policy(args.policy)
    ps = require_family(pol.ps, "explain (the paper's per-point method over a family's lengths)")
    if args.measurements:
        if args.zero_x is None:
            raise ArmtwinError("explain --measurements needs --zero-x METRES (TCP_x measured on "
                               "the real arm at the all-zero pose)")
        meas = read_measurements(args.measurements, ps, limits=ps)
        res = explain(ps, meas.q, meas.tcp, zero_x=args.zero_x, source=f"real arm ({shown(meas.path)})")
    else:
        from armtwin.twin import Twin
        from armtwin.workflows.rollout import sample_policy_poses

        if path_file:
            from armtwin.workflows.plan_any import sample_path_poses

            Q = sample_path_poses(pol, args.samples, seed=args.seed)
        else:
            Q = sample_policy_poses(pol, args.samples, seed=args.seed)
        with Twin(ps, None) as twin:
            _, tcp = twin.check_batch(Q)
            zero_x = args.zero_x
            if zero_x is None:
                zero = np.zeros(ps.nq)
                zero_x = float(twin.tcp(np.clip(zero, ps.lower, ps.upper))[0]) if np.all(ps.within_limits(zero)) else None
        res = explain(ps, Q, tcp, zero_x=zero_x, source="twin (PyBullet)")
    from armtwin.workflows.risk import explain_uncertainty

    if path_file:
        from armtwin.workflows.plan_any import path_poses
        from armtwin.workflows.risk import explain_paths_uncertainty

        risk = explain_paths_uncertainty(ps, pol.scene(), [path_poses(pol)], res.samples_q, res.samples_tcp,
                                         zero_x=res.zero_x, seed=args.seed)
    else:
        risk = explain_uncertainty(pol, res.samples_q, res.samples_tcp, zero_x=res.zero_x, seed=args.seed)
    if args.plot:
        from armtwin.view.plots import plot_explain

        plot_explain(res, ps, args.plot)
    for text in res.warnings:
        sys.stderr.write(f"armtwin: warning: {shown(text)}\n")
    if args.json:
        print_json(dict(res.to_json(), uncertain_path_states=risk))
    else:
        sys.stdout.write(res.table() + "\n")
        if res.skipped:
            sys.stdout.write(f"({res.skipped} sampled poses skipped: singular per-point system)\n")
        worst = max(res.avg_dev_pct.values())
        paper = ps.family.paper_deviation
        sys.stdout.write(f"largest average deviation {worst:.3g} %" + (f" (paper, {paper})" if paper else "") + "\n")
        sys.stdout.write(_risk_line(risk) + "\n")
    if args.plot:
        sys.stderr.write(f"wrote plot {shown(args.plot)}\n")
    return 0
