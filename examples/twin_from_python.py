"""The twin from Python: a robot from its parameter set, FK, collision checks, a transition table,
an exact plan to a goal, the plan rolled out and checked, and a picture.

    python examples/twin_from_python.py                          # hebi-rrr, its default goal
    python examples/twin_from_python.py --robot makeblock-rrp --set l3=0.08 --png twin.png

Every step is a library call the command line also uses (``armtwin fk``, ``check``, ``train``,
``run``, ``render``); see docs/architecture.md for the API. It takes a few seconds (the table
of 16^3 states is cached on disk after the first run).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from armtwin.errors import ArmtwinError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--robot", default="hebi-rrr", help="built-in robot or parameter-set TOML (default hebi-rrr)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a value (repeatable)")
    ap.add_argument("--bins", type=int, default=16, help="grid bins per joint (default 16)")
    ap.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "Z"),
                    help="goal TCP in m (default: the family's default goal)")
    ap.add_argument("--png", metavar="FILE", help="also render the twin at the plan's last state to FILE")
    args = ap.parse_args(argv)
    try:
        run(args)
    except ArmtwinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def run(args) -> None:
    from armtwin.rl import Grid, build_table, goal_states, outcomes, rollout, shortest_path
    from armtwin.rl.envs import FAMILY_DEFAULTS
    from armtwin.twin import Twin, load_scene
    from armtwin.urdf import load_robot

    # 1. the model: a parameter set (lengths, limits, mapping) and its symbolic FK
    ps = load_robot(args.robot, overrides=args.set)
    q = ps.home
    print(f"{ps.name} ({ps.family.name}): joints {ps.family.joint_types}, lengths "
          + ", ".join(f"{k} {v:.4f} m" for k, v in ps.lengths.items()))
    # 2. the twin: its URDF in headless PyBullet, in the family's default scene
    scene = load_scene("default", family=ps.family.name)
    with Twin(ps, scene) as twin:
        print(f"home {np.round(q, 4).tolist()}: TCP model {np.round(ps.tcp(q), 5).tolist()} m, "
              f"twin {np.round(twin.tcp(q), 5).tolist()} m, collides: {twin.in_collision(q)}")
        rng = np.random.default_rng(0)
        Q = rng.uniform(ps.lower, ps.upper, size=(1000, 3))
        collides, _ = twin.check_batch(Q)                     # many states in one call
        print(f"{collides.sum()} of {len(Q)} random joint states collide in scene {scene.name!r}")
        # 3. the transition table of a joint grid (cached on disk), then the exact shortest plan
        grid = Grid.for_robot(ps, args.bins)
        table = build_table(twin, grid)
        defaults = FAMILY_DEFAULTS[ps.family.name]
        goal = np.asarray(args.goal if args.goal is not None else defaults["goal"], dtype=float)
        mask = goal_states(table, goal, defaults["tolerance"])
        out = outcomes(table, mask)
        plan = shortest_path(table.next_state, out)
        start = int(grid.nearest(q))
        states = rollout(plan.policy, table.next_state, out, start, max_steps=500)
        path_q = grid.q(states)
        reached = bool(mask[states[-1]])
        print(f"table: {grid.n_states} states, {int(table.collides.sum())} colliding; goal "
              f"{goal.tolist()} within {defaults['tolerance']} m: {int(mask.sum())} states")
        print(f"plan from home: {len(states) - 1} steps, reached: {reached}, final TCP "
              f"{np.round(table.tcp[states[-1]].astype(float), 4).tolist()} m")
        # 4. check the plan on the twin state by state (the table also proved every move between)
        assert not twin.check_batch(path_q)[0].any()
        if args.png:
            from armtwin.io import save_png

            twin.add_marker(goal, radius=defaults["tolerance"] / 2, rgba=(0.1, 0.8, 0.2, 1.0))
            save_png(twin.render(path_q[-1], width=480, height=360), args.png)
            print(f"wrote {args.png}")


if __name__ == "__main__":
    raise SystemExit(main())
