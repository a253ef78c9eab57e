"""Commands about one robot description: urdf, fk, check, render."""

from __future__ import annotations

import sys

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write
from armtwin.text import shown

from .common import (
    add_command,
    add_force_arg,
    check_output,
    finite_float,
    fmt_vec,
    int_range,
    print_json,
    robot_from_args,
    scene_from_args,
)

#: the largest picture ``render`` makes (pixels per side)
MAX_RENDER_SIDE = 4096


def register(sub) -> None:
    p = add_command(sub, "urdf", cmd_urdf, "write the URDF of a parameter set",
                    "Write the URDF generated from a parameter set (deterministic text).")
    p.add_argument("-o", "--output", metavar="FILE", help="output file (default: stdout); written atomically")
    add_force_arg(p)

    p = add_command(sub, "fk", cmd_fk, "TCP of a joint state: symbolic model and twin side by side",
                    "Print the TCP position (m, base frame) of joint state Q1 Q2 Q3 from the symbolic model "
                    "(docs/kinematics.md) and from the PyBullet twin.")
    p.add_argument("q", nargs=3, type=finite_float, metavar="Q", help="joint values, base to tip (rad, or m for a linear axis)")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = add_command(sub, "check", cmd_check, "collision self-test of the twin",
                    "Load the twin in headless PyBullet and run its collision self-test: the home pose is free, "
                    "every link pair is checked or allowed to touch, shapes are primitives.", scene=True)
    p.add_argument("--samples", type=int_range(1, 1_000_000), default=2000,
                   help="random states to sample (default 2000, at most 1000000)")

    p = add_command(sub, "render", cmd_render, "render the twin to a PNG (headless)",
                    "Render the twin at a joint state with PyBullet's TinyRenderer; links in collision are red.",
                    scene=True)
    p.add_argument("--q", nargs=3, type=finite_float, metavar="Q", help="joint state (default: home)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="PNG file to write")
    add_force_arg(p)
    p.add_argument("--size", default="640x480", metavar="WxH",
                   help=f"image size in pixels (default 640x480, at most {MAX_RENDER_SIDE} per side)")


def cmd_urdf(args) -> int:
    check_output(args, args.output, what="URDF")
    ps = robot_from_args(args)
    text = ps.urdf()
    if args.output:
        atomic_write(args.output, text)
        print(f"wrote {shown(args.output)} ({shown(ps.name)}, {len(text)} bytes)", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def cmd_fk(args) -> int:
    from armtwin.twin import Twin

    ps = robot_from_args(args)
    q = ps.check_q(args.q)
    sym = ps.tcp(q)
    with Twin(ps, None) as twin:
        bullet = twin.tcp(q)
    diff = float(np.abs(bullet - sym).max())
    if args.json:
        print_json({"robot": ps.name, "q": q, "tcp_symbolic_m": sym, "tcp_twin_m": bullet, "max_abs_difference_m": diff})
        return 0
    units = [ps.family.joint_unit(j) for j in range(3)]
    print(f"{shown(ps.name)} ({ps.family.name}) at q = " + ", ".join(f"{v:g} {u}" for v, u in zip(q, units)))
    print(f"{'':10s}{'x [m]':>12s}{'y [m]':>12s}{'z [m]':>12s}")
    for label, v in (("symbolic", sym), ("twin", bullet)):
        print(f"{label:10s}" + "".join(f"{c:12.6f}" for c in v))
    print(f"max |difference| {diff:.2e} m")
    return 0


def cmd_check(args) -> int:
    from armtwin.twin import Twin
    from armtwin.twin.selftest import self_test

    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    with Twin(ps, scene) as twin:
        results = self_test(twin, samples=args.samples)
    print(f"{shown(ps.name)} ({ps.family.name}) in scene {shown(scene.name)}: {len(scene.obstacles)} obstacles"
          + (f" + ground at z = {scene.ground_z:g} m" if scene.ground_z is not None else ""))
    for r in results:
        print(f"  [{'ok' if r.ok else 'FAIL'}] {shown(r.name)}: {shown(r.detail)}")
    failed = [r for r in results if not r.ok]
    print("check passed" if not failed else f"check FAILED ({len(failed)} of {len(results)})")
    return 1 if failed else 0


def cmd_render(args) -> int:
    from armtwin.io import save_png
    from armtwin.twin import Twin

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ArmtwinError(f"--size expects WIDTHxHEIGHT in pixels, e.g. 640x480; got {args.size!r}") from None
    if not (1 <= w <= MAX_RENDER_SIDE and 1 <= h <= MAX_RENDER_SIDE):
        raise ArmtwinError(f"--size must be 1..{MAX_RENDER_SIDE} pixels per side; got {args.size!r}")
    check_output(args, args.output, what="PNG")
    ps = robot_from_args(args)
    q = ps.check_q(args.q, what="--q") if args.q else ps.home
    with Twin(ps, scene_from_args(args, ps)) as twin:
        rgb = twin.render(q, width=w, height=h)
        hits = twin.contacts()
    save_png(rgb, args.output)
    print(f"wrote {shown(args.output)} ({w}x{h}); TCP {fmt_vec(ps.tcp(q))} m; "
          + (f"in collision: {hits}" if hits else "collision-free"), file=sys.stderr)
    return 0
