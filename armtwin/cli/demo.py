"""``armtwin demo``: the paper's sim-to-real correction loop in one command
(:mod:`armtwin.workflows.correction` does the work; see its docstring for the six stages).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from armtwin.errors import ArmtwinError


from .common import (add_force_arg, add_scene_arg, check_fill_cost, check_grid_cost, coordinate, distance, nonnegative_float, positive_int, print_json, seed_int)



def register(sub) -> None:
    p = sub.add_parser(
        "demo", help="the sim-to-real correction loop, end to end, on a simulated arm",
        description="Train in an inaccurate twin, execute on a simulated 'real' arm, measure the TCP, identify "
        "the link lengths, rewrite the URDF, retrain, and show the TCP error before and after.",
    )
    p.add_argument("--robot", default="hebi-rrr", metavar="ROBOT",
                   help="the true robot: built-in name or TOML (default hebi-rrr; try makeblock-rrp)")
    p.add_argument("--true-set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a value of the true robot (repeatable)")
    p.add_argument("--twin-set", action="append", default=[], metavar="NAME=VALUE",
                   help="the initial twin's wrong values (repeatable; default: two lengths a few cm off)")
    add_scene_arg(p)
    p.add_argument("--bins", type=positive_int, nargs="+", metavar="N",
                   help="grid bins, one value or one per joint (default per family)")
    p.add_argument("--targets", type=positive_int, default=4, metavar="K",
                   help="how many of the default pick/place targets to visit (default 4)")
    p.add_argument("--target", nargs=3, type=coordinate, action="append", metavar=("X", "Y", "Z"),
                   help="a target point (m, base frame) instead of the defaults (repeatable)")
    p.add_argument("--tolerance", type=distance, default=None, metavar="M",
                   help="goal tolerance of the planner (m; default: half the grid resolution)")
    p.add_argument("--poses", type=positive_int, default=12, metavar="K", help="measurement poses (default 12)")
    p.add_argument("--noise", type=nonnegative_float, default=0.001, metavar="M",
                   help="TCP measurement noise sigma of the simulated arm (m, default 0.001)")
    p.add_argument("--feedback-noise", type=nonnegative_float, default=0.0005, metavar="RAD",
                   help="joint feedback noise sigma of the simulated arm (default 0.0005)")
    p.add_argument("--planner", default="shortest", choices=("shortest", "value", "policy"))
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the simulated arm's noise (default 0)")
    p.add_argument("-o", "--output", "--out", dest="out", default="armtwin-demo", metavar="DIR",
                   help="output folder (default ./armtwin-demo; --out is the older spelling)")
    add_force_arg(p, "the results in an output folder that holds some already")
    p.add_argument("--no-cache", action="store_true", help="do not use the transition-table cache")
    p.add_argument("--json", action="store_true", help="print report.json to stdout instead of the text report")
    p.add_argument("--view", action="store_true",
                   help="show the runs in the live 3D view: the true arm with the twin before (red) and after "
                   "(blue) correction drawn over it (needs armtwin[view])")
    p.add_argument("--view-hold", type=nonnegative_float, default=None, metavar="S",
                   help="with --view: keep the view open S seconds at the end (default: until Ctrl-C)")
    from .view import add_view_address_args

    add_view_address_args(p)
    from .correct import add_online_demo_args

    add_online_demo_args(p)
    p.set_defaults(func=cmd_demo)


def _check_out_folder(out, force: bool) -> None:
    """Refuse, before any work, an --out that is a file, or a folder holding files unless --force."""
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise ArmtwinError(f"--output {folder} is a file; expected a folder for the demo's results")
    if folder.is_dir() and any(folder.iterdir()) and not force:
        raise ArmtwinError(f"--output {folder} already holds files (earlier results?); refusing to overwrite them "
                           "(expected an empty or new folder, or --force)")


def cmd_demo(args) -> int:
    from armtwin.twin import robot_scene
    from armtwin.workflows.correction import demo_setup, run_demo, text_report
    from armtwin.workflows.progress import Stages

    if args.noise < 0 or args.feedback_noise < 0:
        raise ArmtwinError("--noise and --feedback-noise must be >= 0")
    _check_out_folder(args.out, args.force)
    from .correct import check_online_demo_args

    check_online_demo_args(args)
    true_ps, twin_ps, targets, bins = demo_setup(args.robot, true_set=args.true_set, twin_set=args.twin_set,
                                                 targets=args.target, n_targets=args.targets, bins=args.bins)
    n_states = int(np.prod(np.broadcast_to(np.asarray(bins), (true_ps.nq,))))
    what = f"--bins {' '.join(str(b) for b in np.atleast_1d(bins))}"
    check_grid_cost(n_states, what)
    scene = robot_scene(args.scene, true_ps)
    from armtwin.rl import Grid

    per_joint = tuple(int(b) for b in np.broadcast_to(np.asarray(bins), (true_ps.nq,)))
    check_fill_cost(true_ps, Grid.for_robot(true_ps, per_joint), len(scene.obstacles), what)
    if args.online:           # the twin corrects itself while the arm works (armtwin.workflows.online_demo)
        from .correct import online_demo

        return online_demo(args, true_ps, twin_ps, scene, targets, bins)
    views = []

    def make_view(loop):
        from armtwin.view import DemoView

        views.append(DemoView(true_ps, loop.scene, targets, lambda: loop.tolerance, host=args.view_host, port=args.view_port))
        return views[-1]

    try:
        report = run_demo(true_ps, twin_ps, scene, targets, bins, out=args.out, stages=Stages(6, sys.stderr),
                          view=make_view if args.view else None, tolerance=args.tolerance, poses=args.poses,
                          noise=args.noise, feedback_noise=args.feedback_noise, planner=args.planner,
                          seed=args.seed, cache_dir=False if args.no_cache else None)
        if args.json:
            print_json(report)
        else:
            print(text_report(report))
        for v in views:
            v.hold(args.view_hold)
    finally:
        for v in views:
            v.close()
    return 0
