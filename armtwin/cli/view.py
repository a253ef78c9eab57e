"""``armtwin view``: the live 3D view of a robot's twin in the browser (viser).

    armtwin view ROBOT [--set NAME=VALUE] [--scene FILE] [--policy P.npz] [--start Q ...]
                       [--view-host H] [--view-port N] [--duration S]

Serves the view (127.0.0.1 and a free port unless told otherwise), prints the URL to open and
runs until Ctrl-C (or for ``--duration`` seconds). Joint sliders move the twin; the read-out
shows the TCP from the symbolic model and from the twin. With ``--policy`` (a file written by
``armtwin train``) it draws the planned TCP path from the sliders' state, marks the goal with
its tolerance sphere, and a "Play plan" button animates the plan; a policy trained with
``--samples`` colours the plan's states by their risk (the larger of the state's collision
probability and that of the move the plan makes from it).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec

from .common import (add_q_arg, add_robot_args, add_scene_arg, port_int, positive_float, positive_int,
                     require_file, robot_from_args, scene_from_args)


def register(sub) -> None:
    p = sub.add_parser(
        "view", help="live 3D view of the twin in the browser (viser), with joint sliders",
        description=__doc__.split("\n\n", 2)[2] if __doc__ else None,
    )
    add_robot_args(p)
    add_scene_arg(p, default=None)  # None: the policy's scene, else the family's default scene
    for action in p._actions:
        if action.dest == "scene":
            action.help = ("scene TOML file, a built-in scene name, 'default' or 'none' (default: the policy's "
                           "scene with --policy, else the robot family's default scene)")
    p.add_argument("--policy", metavar="P.npz", help="a policy file from 'armtwin train': draw and play its plan")
    add_q_arg(p, "--start", what="initial joint state", default_text="the robot's home pose")
    add_view_address_args(p)
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="close the view after S seconds (for scripts and tests; default: run until Ctrl-C)")
    p.add_argument("--max-steps", type=positive_int, default=500, help="longest plan to draw (default 500 steps)")
    p.add_argument("--foxglove", nargs="?", const=8765, default=None, type=port_int, metavar="PORT",
                   help="also serve the twin to Foxglove on ws://127.0.0.1:PORT (default 8765; 0 = any free port; "
                   "armtwin[ros]): the sliders' joint state, TF, TCP, verdict, URDF and scene")
    p.add_argument("--dt", type=positive_float, default=0.05, help="seconds per plan step when playing (default 0.05)")
    p.set_defaults(func=cmd_view)


def add_view_address_args(p) -> None:
    """``--view-host`` and ``--view-port``: where the live view listens (``--host``/``--port`` are
    older spellings, kept working; ``--port`` elsewhere is a serial device)."""
    import argparse as ap

    p.add_argument("--view-host", "--host", dest="view_host", default="127.0.0.1", metavar="HOST",
                   help="address the view listens on (default 127.0.0.1; anything else is reachable from the network)")
    p.add_argument("--view-port", dest="view_port", type=port_int, default=0, metavar="N",
                   help="the view's TCP port 0..65535 (default 0: any free port; a busy port is an error)")
    p.add_argument("--port", dest="view_port", type=port_int, help=ap.SUPPRESS)


def policy_planner(path: str, ps, scene, max_steps: int = 500):
    """From a policy file: a planner ``q -> (path_q, path_tcp)``, the goal, its tolerance and the scene.

    ``scene`` None takes the policy's own scene; a policy for another robot (URDF) or another
    scene raises ArmtwinError.
    """
    from armtwin.rl import load_policy
    from armtwin.workflows.risk import plan_risk
    from armtwin.workflows.rollout import rollout_from

    if max_steps < 1:
        raise ArmtwinError(f"--max-steps must be >= 1; got {max_steps}")
    from armtwin.rl.path_io import is_path_file

    if is_path_file(path):              # a lattice plan: joined from the sliders' state
        from armtwin.workflows.plan_any import path_view_planner

        return path_view_planner(path, ps, scene)
    pol = load_policy(path, ps)
    if scene is None:
        scene = pol.scene()
    elif scene.hash() != pol.scene_hash:
        raise ArmtwinError(f"policy {path} was trained in another scene than {scene.name!r}; expected the "
                           "scene it was trained in (leave out --scene to use it)")
    table_tcp = np.asarray(pol.tcp, dtype=float)
    risk = plan_risk(pol)

    def planner(q):
        run = rollout_from(pol, np.asarray(q, dtype=float), max_steps=max_steps)
        states = run.states if run.exact_q is None else np.append(run.states, run.states[-1])   # the exact end
        tcp = table_tcp[states]
        if run.exact_q is not None:
            tcp[-1] = pol.ps.tcp(run.exact_q)
        return run.path_q[1:], tcp, None if risk is None else risk[states]

    return planner, np.asarray(pol.goal, dtype=float), float(pol.tolerance), scene


def _foxglove_feed(args, ps, scene):
    """With ``--foxglove``: a callable ``feed(q)`` that publishes the twin at ``q`` to the live
    Foxglove server (every call: the sliders' state ten times a second), and ``feed.close()``."""
    if args.foxglove is None:
        return None
    import sys

    from armtwin.bridge.feed import stream_bus
    from armtwin.bridge.mirroring import Sampler
    from armtwin.bridge.stream import RunInfo
    from armtwin.twin import Twin

    twin = Twin(ps, scene)
    bus = stream_bus(foxglove_port=args.foxglove,
                     announce=lambda url: sys.stderr.write(f"foxglove: {url} (in Foxglove: Open connection -> "
                                                           "Foxglove WebSocket)\n"))
    try:
        bus.open(RunInfo.from_twin(twin, "view"))
    except BaseException:
        twin.close()
        raise
    return _FoxgloveFeed(twin, bus, Sampler(twin, bus=bus, epoch=time.time() - time.monotonic()))


class _FoxgloveFeed:
    """The twin at the sliders' joint state, published as samples (``feed(q)``)."""

    def __init__(self, twin, bus, sampler):
        self.twin, self.bus, self.sampler = twin, bus, sampler
        self.seq = 0

    def __call__(self, q) -> None:
        from armtwin.bridge.backend import JointState

        self.seq += 1
        self.sampler(JointState(time.monotonic(), np.asarray(q, dtype=float), None, self.seq, True), age=0.0)

    def close(self) -> None:
        try:
            self.bus.close()
        finally:
            self.twin.close()


def cmd_view(args) -> int:
    from armtwin.view import TwinView
    from armtwin.view.controls import JointControls

    ps = robot_from_args(args)
    scene = scene_from_args(args, ps) if args.scene is not None else None
    start = ps.check_q(args.start, "--start") if args.start is not None else None
    if not 0 <= args.view_port <= 65535:
        raise ArmtwinError(f"--view-port must be 0..65535 (0 = any free port); got {args.view_port}")
    planner = goal = None
    tolerance = 0.0
    if args.policy:
        require_file(args.policy, "policy file")
        planner, goal, tolerance, scene = policy_planner(args.policy, ps, scene, args.max_steps)
    elif scene is None:
        scene = scene_from_args(argparse.Namespace(scene="default"), ps)
    with TwinView(ps, scene, host=args.view_host, port=args.view_port) as view:
        if goal is not None:
            view.add_point("goal", goal, tolerance)
        controls = JointControls(view, q0=start, planner=planner, dt=args.dt)
        view.set_status("sliders move the twin" + (" · 'Play plan' animates the policy" if planner else ""))
        deadline = None if args.duration is None else time.monotonic() + args.duration
        live = _foxglove_feed(args, ps, scene)
        try:
            while deadline is None or time.monotonic() < deadline:
                if live is not None:
                    live(controls.q)
                time.sleep(0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic())))
        except KeyboardInterrupt as exc:
            if getattr(exc, "signum", None) is not None:
                raise                      # SIGTERM / SIGHUP: the view closes, exit 128 + N
        finally:
            if live is not None:
                live.close()
        frame = view.flush()
    q = controls.q
    twin = "outside limits" if frame.tcp_twin is None else fmt_vec(frame.tcp_twin)
    print(f"q = {fmt_vec(q)}  TCP model = {fmt_vec(frame.tcp_model)} m  TCP twin = {twin} m  "
          f"collision = {'yes' if frame.collision else 'no'}")
    return 0
