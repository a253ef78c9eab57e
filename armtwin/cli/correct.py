"""``--correct`` on ``mirror``, ``execute`` and ``pick-place --backend``: the twin corrects itself
while the arm works (:mod:`armtwin.workflows.self_correct`, :mod:`armtwin.workflows.live_plan`),
and the simulated arm's tracker options (``--drift``, ``--glitch-rate``)."""
from __future__ import annotations

import contextlib
import sys
import time

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec

from .common import _Number, nonnegative_float, positive_float

#: options that mean something only with --correct: (dest, default)
_CORRECT_ONLY = (("tcp_source", None), ("tcp_rate", 20.0), ("tcp_sigma", 0.001), ("tcp_clock", "unix"),
                 ("tcp_frame", None), ("time_tolerance", 0.02), ("forget", 1.0), ("gate", 5.0), ("swap_sigmas", 3.0),
                 ("swap_mm", 1.0), ("correct_dir", "."), ("scheduler", None), ("dwell", 1.0))


def add_correct_args(p, *, refill: bool = True) -> None:
    """The options of the online correction and of the simulated tracker."""
    g = p.add_argument_group(
        "online correction (--correct)", "Identify the link lengths (a URDF arm: its chain's identifiable origin "
        "translations) while the arm works, from a TCP source; write ROBOT-corrected-K.toml/.urdf and swap the twin "
        "when the estimate has moved (docs/identify.md).")
    g.add_argument("--correct", action="store_true",
                   help="correct the twin while the arm works: estimate its lengths (a URDF arm: its joint origins) "
                   "from the TCP source, write a "
                   "numbered parameter set and URDF and swap the twin when the estimate has moved"
                   + ("; plans follow the corrected twin" if refill else ""))
    g.add_argument("--tcp-source", metavar="SOURCE",
                   help="where TCP measurements come from: sim (the simulated arm's tracker; the default with "
                   "--backend sim), udp://127.0.0.1:PORT (JSON lines a tracker sends to this address; PORT 0: any "
                   "free port, printed) or a serial port (/dev/ttyUSB0, serial:/dev/ttyACM0?baud=115200)")
    g.add_argument("--tcp-rate", type=positive_float, default=20.0, metavar="HZ",
                   help="sim: the tracker's rate (default 20)")
    g.add_argument("--tcp-sigma", type=_Number("sigma", gt=0.0, le=1.0), default=0.001, metavar="M",
                   help="standard error of TCP samples that carry none (m, default 0.001)")
    g.add_argument("--tcp-clock", choices=("unix", "arm"), default="unix",
                   help="the time stamps of TCP lines: unix (time.time() of the tracker's computer, the default) or "
                   "arm (the arm's clock already)")
    g.add_argument("--tcp-frame", action="append", metavar="NAME",
                   help="a frame name TCP lines may carry (repeatable; default: the robot's name and its base link)")
    g.add_argument("--time-tolerance", type=nonnegative_float, default=0.02, metavar="S",
                   help="largest distance in time between a TCP sample and the joint samples it is matched with "
                   "(default 0.02)")
    g.add_argument("--forget", type=_Number("forget", ge=0.5, le=1.0), default=1.0, metavar="LAMBDA",
                   help="forgetting factor: a memory of 1/(1-LAMBDA) samples, to follow a drifting length (default "
                   "1: none; e.g. 0.99)")
    g.add_argument("--gate", type=positive_float, default=5.0, metavar="SIGMAS",
                   help="reject TCP samples further than this from the estimate (a tracker glitch; default 5)")
    g.add_argument("--swap-sigmas", type=positive_float, default=3.0, metavar="K",
                   help="swap the twin when the estimate is more than K standard errors from it (default 3) ...")
    g.add_argument("--swap-mm", type=positive_float, default=1.0, metavar="MM",
                   help="... and changes the TCP by more than MM somewhere in the workspace (default 1)")
    g.add_argument("--correct-dir", default=".", metavar="DIR",
                   help="folder of the corrected ROBOT-corrected-K.toml and .urdf (default: here; never over a file)")
    if refill:
        g.add_argument("--scheduler", metavar="ADDR",
                       help="refill the corrected twin's tables on this Dask cluster (tcp://HOST:PORT or a scheduler "
                       "file; default: a worker process here)")
        g.add_argument("--dwell", type=_Number("dwell", ge=0.0, le=60.0), default=1.0, metavar="S",
                       help="rest this long at a grasp, a release or a policy's goal while the twin corrects itself, "
                       "and aim again at the point on a newer twin (s of the arm's clock, default 1; 0: no rest)")
    g.add_argument("--drift", metavar="NAME=M/S",
                   help="sim: a length of the true arm changes over time, e.g. l3=+0.001/60 (1 mm per minute)")
    g.add_argument("--glitch-rate", type=_Number("fraction", ge=0.0, le=1.0), default=0.0, metavar="F",
                   help="sim: the fraction of TCP measurements that are glitches (a tracker losing its marker)")
    g.add_argument("--glitch-size", type=_Number("size", ge=0.0, le=10.0), default=0.05, metavar="M",
                   help="sim: how far a glitch is off (m, default 0.05)")


def sim_options(args) -> dict:
    """The simulated arm's drift and tracker glitches (``SimBackend`` options)."""
    out: dict = {}
    if getattr(args, "drift", None):
        out["drift"] = args.drift
    if getattr(args, "glitch_rate", 0.0):
        out["faults"] = {"tcp_glitch_rate": float(args.glitch_rate), "tcp_glitch_size": float(args.glitch_size)}
    return out


def check_sim_options(args) -> None:
    if getattr(args, "backend", None) != "sim" and (getattr(args, "drift", None) or getattr(args, "glitch_rate", 0.0)):
        raise ArmtwinError(f"--drift and --glitch-rate change the simulated arm; expected --backend sim, got --backend "
                           f"{args.backend}")


def check_correct_args(args) -> None:
    """Correction options without --correct, and what --correct needs, before any work."""
    check_sim_options(args)
    if not getattr(args, "correct", False):
        given = [f"--{dest.replace('_', '-')}" for dest, default in _CORRECT_ONLY
                 if hasattr(args, dest) and getattr(args, dest) != default]
        if given:
            raise ArmtwinError(f"{', '.join(given)} configure the online correction; expected them with --correct")
        return
    if getattr(args, "backend", None) is None:
        raise ArmtwinError("--correct corrects the twin of an arm at work; expected --backend sim|hebi|makeblock")
    source = args.tcp_source or ("sim" if args.backend == "sim" else None)
    if source is None:
        raise ArmtwinError(f"--correct with --backend {args.backend} needs a TCP source: --tcp-source "
                           "udp://127.0.0.1:PORT or a serial port (JSON lines from a tracker, docs/identify.md)")
    if source == "sim" and args.backend != "sim":
        raise ArmtwinError(f"--tcp-source sim is the simulated arm's tracker; with --backend {args.backend} expected "
                           "udp://127.0.0.1:PORT or a serial port")
    if source != "sim" and args.tcp_clock == "unix" and getattr(args, "fast", False):
        raise ArmtwinError("--fast runs the arm on a virtual clock, which a tracker's Unix time stamps cannot match; "
                           "expected a real-time run (without --fast), or --tcp-clock arm")
    args.tcp_source = source


def open_corrector(args, ps, scene, backend, twin, *, bus=None, log=None, client=None):
    """The :class:`~armtwin.workflows.self_correct.SelfCorrector` of the command's options, its
    TCP source opened (the backend connected already), ``twin`` attached as its first slot."""
    from armtwin.bridge import TcpMatcher, open_tcp_source
    from armtwin.workflows.self_correct import CorrectOptions, SelfCorrector

    spec = args.tcp_source
    if spec == "sim":
        source = open_tcp_source("sim", backend=backend, rate_hz=args.tcp_rate)
    else:
        root = next((n for n, i in twin.link_index.items() if i == -1), None)
        frames = tuple(args.tcp_frame) if args.tcp_frame else tuple(f for f in (ps.name, root) if f)
        offset = float(backend.clock()) - time.time() if args.tcp_clock == "unix" else 0.0
        source = open_tcp_source(spec, frames=frames, clock=backend.clock, clock_offset=offset,
                                 default_sigma=args.tcp_sigma)
    try:
        opts = CorrectOptions(forget=args.forget, gate_sigmas=args.gate, swap_sigmas=args.swap_sigmas,
                              swap_tcp_m=args.swap_mm / 1000.0, default_sigma=args.tcp_sigma, out_dir=args.correct_dir,
                              wait=not getattr(backend, "realtime", True),
                              cache_dir=False if getattr(args, "no_cache", False) else None)
        corrector = SelfCorrector(ps, scene, source, options=opts, matcher=TcpMatcher(args.time_tolerance), bus=bus,
                                  client=client, log=log or _log)
    except BaseException:
        source.close()
        raise
    corrector.attach(twin)
    address = getattr(source, "address", None)
    if address is not None:             # said once the loop is about to read it (lines are stale after 1 s)
        sys.stderr.write(f"tcp source: listening on udp://{address[0]}:{address[1]}\n")
        sys.stderr.flush()
    return corrector


def _log(text: str) -> None:
    sys.stderr.write(("\n" if sys.stderr.isatty() else "") + f"armtwin: {text}\n")
    sys.stderr.flush()


def start_mirror_correction(args, ps, scene, backend, twin, bus, status, view=None):
    """For ``mirror --correct``: ``(corrector, twin for the loop, on_cycle, status for mirror())``;
    the status line (and the view's) carry the estimate."""
    corrector = open_corrector(args, ps, scene, backend, twin, bus=bus)
    swap = corrector.slots[0]
    swap.close_retired = True                   # mirroring holds no plan on an old twin
    if status is not None:
        last = [-1e18]

        def show(s) -> None:
            if hasattr(s, "seq") and s.t - last[0] >= 0.2:
                last[0] = s.t
                status(f"seq {s.seq:>7}  {'COLLISION' if s.collision else 'clear'}  "
                       f"{'ok' if s.valid else 'NO FEEDBACK'}  | {corrector.status_line}")

        bus.subscribe(show, name="status", latest=True)
    if view is not None:
        bus.subscribe(lambda s: view.set_status(corrector.status_line), inline=True, name="view-estimate")
    return corrector, swap, lambda state, sample: corrector.step(state, t_unix=sample.t), None


class MirrorCorrection:
    """What ``--correct`` adds to ``mirror`` (nothing without it): the loop's ``twin`` (a
    :class:`~armtwin.bridge.correcting.TwinSwap`), ``on_cycle``, the ``status`` for ``mirror()``;
    the corrector closes when the block ends."""

    def __init__(self, args, ps, scene, backend, twin, bus, status, view=None):
        self.twin, self.status, self.on_cycle, self.corrector = twin, status, None, None
        if args.correct:
            self.corrector, self.twin, self.on_cycle, self.status = start_mirror_correction(
                args, ps, scene, backend, twin, bus, status, view)

    def __enter__(self) -> "MirrorCorrection":
        return self

    def __exit__(self, *exc: object) -> None:
        if self.corrector is not None:
            self.corrector.close()

    def summary(self) -> dict:
        return {} if self.corrector is None else {"correction": self.corrector.summary()}

    def print_summary(self) -> None:
        if self.corrector is not None:
            print_correction(self.corrector.summary())


def correction_lines(summary: dict) -> list[str]:
    """The correction's summary as text lines."""
    lines = []
    names = list((summary.get("twin_parameters") or {}).keys())
    est, std = summary.get("parameters"), summary.get("std")
    if est is None or std is None:
        lines.append(f"online estimate: none yet ({summary.get('last_check') or 'no observations'})")
    else:
        lines.append("online estimate: " + ", ".join(f"{k} = {est[k]:.4f} ± {1000 * std[k]:.2f} mm" for k in names)
                     + f"; condition number {summary['condition_number']:.3g}")
    if summary.get("held"):
        lines.append(f"held at the URDF's values (TCP positions cannot tell them apart): {', '.join(summary['held'])}")
    src = summary["tcp_source"]
    rej = ", ".join(f"{n} {k}" for k, n in sorted(src["rejected"].items())) or "none"
    unm = ", ".join(f"{n} {k}" for k, n in sorted(src["unmatched"].items())) or "none"
    lines.append(f"TCP samples: {src['lines']} read, {src['matched']} matched to joint samples (unmatched: {unm}); "
                 f"lines rejected: {rej}; {summary['observations']} in the estimate, {summary['outliers']} rejected "
                 "by the gate")
    if src.get("last_rejection"):
        lines.append(f"  last rejected line: {src['last_rejection']}")
    for s in summary["swaps"]:
        lines.append(f"twin {s['version']} in use from t={s['t']:.2f} s: {s['params']}, {s['urdf']} (moved "
                     f"{s['moved_sigmas']:.1f} sigmas, {1000 * s['tcp_effect_m']:.1f} mm of TCP)")
    if not summary["swaps"]:
        lines.append(f"the twin was not swapped ({summary.get('last_check') or 'no estimate yet'})")
    if summary.get("swap_last_refusal"):
        lines.append(f"  a swap waited: {summary['swap_last_refusal']}")
    sug = summary.get("suggestion")
    if sug:
        lines.append(f"the information is poor (condition number {sug['condition_number']:.3g}, rank {sug['rank']}): "
                     f"the most informative next pose is q={fmt_vec(sug['q'])} (among {sug['among']} {sug['what']})")
    for s in summary.get("skipped", [])[:3]:
        lines.append(f"  no parameter set from the estimate at {s}")
    return lines


def print_correction(summary: dict, file=None) -> None:
    for line in correction_lines(summary):
        print(line, file=file or sys.stdout)


# --- execute and pick-place with --correct ------------------------------------------------------------
@contextlib.contextmanager
def _refill_client(args):
    if getattr(args, "scheduler", None):
        from armtwin.rl.cluster import open_client

        with open_client(scheduler=args.scheduler, quiet=True) as client:
            yield client
    else:
        yield None


def _run_goals(args, ps, scene, backend, goals_for, *, grid, tolerance, held_radius=None, gripper_objects=None,
               command: str, tables=None, view=None) -> dict:
    """Open the arm, the correction and the stream, plan and drive ``goals_for(twin, arm)``'s
    goals with :class:`~armtwin.workflows.live_plan.LivePlanner`; the report."""
    from armtwin.bridge import SafeArm, open_gripper
    from armtwin.twin import Twin
    from armtwin.workflows.live_plan import LivePlanner
    from armtwin.workflows.travel import settle_tolerance

    from .hil import stream_bus, stream_outputs

    sim = args.backend == "sim"
    streaming = bool(stream_outputs(args)) or getattr(args, "foxglove", None) is not None or view is not None
    corrector = feed = gripper = None
    with _refill_client(args) as client, Twin(ps, scene) as twin, backend:
        try:
            bus = stream_bus(args, view) if streaming else None
            corrector = open_corrector(args, ps, scene, backend, twin, bus=bus, client=client)
            if bus is not None:
                from armtwin.bridge.feed import StreamFeed

                feed_twin = Twin(ps, scene)
                feed = StreamFeed(bus, corrector.attach(feed_twin), backend, command)
                corrector.epoch = feed.epoch()
            arm = SafeArm(backend, corrector.slots[0])
            if gripper_objects is not None or getattr(args, "gripper_port", None):
                gripper = open_gripper(backend, port=getattr(args, "gripper_port", None),
                                       objects=gripper_objects if sim else None)
                gripper.connect()
            planner = LivePlanner(arm, corrector, grid, tolerance=tolerance, held_radius=held_radius,
                                  settle_tol=settle_tolerance(ps, 0.0005), gripper=gripper,
                                  measure_tcp=backend.true_tcp if sim else None,
                                  on_sample=None if feed is None else feed.on_state,
                                  cache_dir=False if getattr(args, "no_cache", False) else None,
                                  dwell_s=float(getattr(args, "dwell", 1.0)), log=_log)
            planner.prepare(tables)
            t0 = backend.clock()
            goals = goals_for(corrector.slots[0], arm)
            results = planner.run(goals)
            final_q = arm.read().q
            seconds = float(backend.clock() - t0)
        finally:
            if gripper is not None:
                gripper.close()
            if feed is not None:
                feed.close()
            summary = corrector.summary() if corrector is not None else None
            if corrector is not None:
                corrector.close()
    return {"results": results, "final_q": [float(v) for v in final_q], "seconds": round(seconds, 3),
            "correction": summary, "backend": args.backend}


def _goal_rows(results) -> list[dict]:
    return [{"name": r.name, "kind": r.kind, "twin_version": r.version, "replans": r.replans, "t_end": r.t_end,
             "tcp_m": r.tcp, "error_m": r.error_m, "path_points": r.points, "gripper": r.gripper,
             "aimed_again": int(r.extra.get("dwells", 0))} for r in results]


def run_task_correcting(args, ps, scene, plan, grid, backend) -> dict:
    """``pick-place --backend B --correct``: the planned task's legs as goals that follow the
    corrected twin; the report in ``run_on_arm``'s shape plus ``goals`` and ``correction``."""
    from armtwin.workflows.live_plan import goals_from_plan

    goals = goals_from_plan(plan)
    out = _run_goals(args, ps, scene, backend, lambda twin, arm: goals, grid=grid, tolerance=plan.tolerance,
                     held_radius=plan.held_radius, gripper_objects=[plan.pick], command="pick-place")
    results = out["results"]
    grips = [r for r in results if r.kind == "grip"]
    by = {r.gripper["action"]: r for r in grips if r.gripper}
    ok = all(r.gripper.get("grasped", True) for r in grips if r.gripper)
    return {"ok": bool(ok), "pick_error_m": by["close"].error_m if "close" in by else None,
            "place_error_m": by["open"].error_m if "open" in by else None,
            "gripper": [dict(r.gripper, t=round(r.t_end, 4)) for r in grips if r.gripper],
            "seconds": out["seconds"], "final_q": out["final_q"], "backend": out["backend"], "lead_in_points": 0,
            "goals": _goal_rows(results), "correction": out["correction"]}


def execute_correcting(args, ps, scene, loaded, goal) -> int:
    """``execute FILE --correct``: a policy (its goal as a TCP target), a task file (its pick and
    place planned again as the task's legs) or a joint path, driven so that the plan follows the
    corrected twin."""
    from armtwin.rl import Grid
    from armtwin.workflows.live_plan import Goal, goals_from_plan

    from .common import json_report, print_json
    from .hil import backend_from_args

    backend = backend_from_args(args, ps, scene)
    tables = None
    held = None
    objects = None
    if loaded.policy is not None:
        pf = loaded.policy
        grid, tolerance, tables = pf.grid, float(pf.tolerance), {None: pf.table}

        def goals_for(twin, arm):
            from armtwin.rl.pickplace import segment_checker
            from armtwin.workflows.rollout import rollout_from
            from armtwin.workflows.travel import arm_q

            q0 = np.clip(arm_q(arm), ps.lower, ps.upper)
            path = rollout_from(pf, q0, segment_collides=segment_checker(twin.current)).path_q
            return [Goal("target", "goal", target=np.asarray(pf.goal, dtype=float), path=path, tolerance=tolerance,
                         dwell=True)]
    elif loaded.gripper:
        from armtwin.rl.pickplace import plan_pick_place
        from armtwin.twin import Twin

        grid = Grid.for_robot(ps, args.plan_bins)
        with Twin(ps, scene) as planning_twin:
            plan = plan_pick_place(planning_twin, loaded.pick, loaded.place, bins=grid, held_radius=loaded.held_radius,
                                   cache_dir=False if args.no_cache else None)
        tolerance, held, objects = plan.tolerance, plan.held_radius, [plan.pick]
        task_goals = goals_from_plan(plan)

        def goals_for(twin, arm):
            return task_goals
    else:
        grid, tolerance = Grid.for_robot(ps, args.plan_bins), 0.01

        def goals_for(twin, arm):
            return [Goal("path", "path", path=np.asarray(loaded.path_q, dtype=float))]
    out = _run_goals(args, ps, scene, backend, goals_for, grid=grid, tolerance=tolerance, held_radius=held,
                     gripper_objects=objects, command="execute", tables=tables)
    rows = _goal_rows(out["results"])
    last = out["results"][-1]
    goal_distance = None
    if goal is not None and last.tcp is not None:
        goal_distance = float(np.linalg.norm(np.asarray(last.tcp) - np.asarray(goal, dtype=float)))
    if args.json:
        print_json(json_report("execute", ps, backend=args.backend, ok=True, corrected=True, goals=rows,
                               final_q=out["final_q"], duration_s=out["seconds"], goal_m=goal,
                               goal_distance_m=goal_distance, fault=None, correction=out["correction"]))
        return 0
    for r in rows:
        err = "" if r["error_m"] is None else f", {1000 * r['error_m']:.1f} mm from its target"
        again = f", planned again {r['replans']} times" if r["replans"] else ""
        print(f"{r['name']}: planned on twin {r['twin_version']}{again}, {r['path_points']} path points{err}")
    print(f"final joints {fmt_vec(out['final_q'])} after {out['seconds']:.2f} s")
    if goal_distance is not None:
        print(f"distance to goal {1000 * goal_distance:.1f} mm")
    print_correction(out["correction"])
    return 0


# --- demo --online ----------------------------------------------------------------------------------
def add_online_demo_args(p) -> None:
    g = p.add_argument_group("online (--online)", "The twin corrects itself while the arm runs its tasks, with no "
                             "measurement campaign (armtwin.workflows.online_demo).")
    g.add_argument("--online", action="store_true",
                   help="identify the lengths from the simulated tracker while the arm visits the targets; swap the "
                   "twin and replan as it corrects itself; report the TCP error over time and the parameters' "
                   "convergence (online.png with armtwin[plot])")
    g.add_argument("--rounds", type=_Number("rounds", integer=True, ge=1, le=1000), default=3, metavar="K",
                   help="--online: visits of every target (default 3)")
    g.add_argument("--drift", metavar="NAME=M/S",
                   help="--online: a length of the true arm changes, e.g. l3=+0.001/60 (1 mm per minute)")
    g.add_argument("--forget", type=_Number("forget", ge=0.5, le=1.0), default=1.0, metavar="LAMBDA",
                   help="--online: forgetting factor (memory 1/(1-LAMBDA) samples; e.g. 0.99 with --drift)")
    g.add_argument("--glitch-rate", type=_Number("fraction", ge=0.0, le=1.0), default=0.02, metavar="F",
                   help="--online: the fraction of tracker samples that are 5 cm glitches (default 0.02)")
    g.add_argument("--tracker-rate", type=positive_float, default=20.0, metavar="HZ",
                   help="--online: the tracker's rate (default 20)")


def check_online_demo_args(args) -> None:
    if args.online:
        if args.view:
            raise ArmtwinError("--view shows the batch demo; --online writes online.png and report.json instead")
        return
    given = [flag for flag, dest, default in (("--rounds", "rounds", 3), ("--drift", "drift", None),
                                              ("--forget", "forget", 1.0), ("--glitch-rate", "glitch_rate", 0.02),
                                              ("--tracker-rate", "tracker_rate", 20.0))
             if getattr(args, dest) != default]
    if given:
        raise ArmtwinError(f"{', '.join(given)} configure the online demo; expected them with --online")


def online_demo(args, true_ps, twin_ps, scene, targets, bins) -> int:
    from armtwin.workflows.online_demo import run_online_demo, text_report
    from armtwin.workflows.progress import Stages

    from .common import print_json

    plot = _has_matplotlib()
    if not plot:
        sys.stderr.write("armtwin: online.png needs matplotlib; install it with: pip install 'armtwin[plot]' (the "
                         "report is written without it)\n")
    if args.drift:
        from armtwin.bridge.sim import parse_drift

        parse_drift(args.drift, true_ps.family.param_names)        # a bad spec before any work
    report = run_online_demo(true_ps, twin_ps, scene, targets, bins, out=args.out, rounds=args.rounds,
                             poses=args.poses, noise=args.noise, feedback_noise=args.feedback_noise,
                             glitch_rate=args.glitch_rate, tracker_hz=args.tracker_rate, drift=args.drift,
                             forget=args.forget, tolerance=args.tolerance, planner=args.planner, seed=args.seed,
                             cache_dir=False if args.no_cache else None, stages=Stages(4, sys.stderr),
                             plot=plot)
    if args.json:
        print_json(report)
    else:
        print(text_report(report))
    return 0


def _has_matplotlib() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None
