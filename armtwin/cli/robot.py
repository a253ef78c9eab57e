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
    add_json_arg,
    add_q_arg,
    check_output,
    fmt_vec,
    int_range,
    joint_state,
    json_report,
    print_json,
    require_file,
    robot_from_args,
    scene_from_args,
)

#: the largest picture ``render`` makes (pixels per side)
MAX_RENDER_SIDE = 4096


def register(sub) -> None:
    p = add_command(sub, "urdf", cmd_urdf, "write the URDF of a robot",
                    "Write the URDF generated from a parameter set (deterministic text), or a URDF robot's file "
                    "with its mesh paths made absolute (what the twin loads).")
    p.add_argument("-o", "--output", metavar="FILE", help="output file (default: stdout); written atomically")
    add_force_arg(p)
    add_json_arg(p, "what was written (needs -o)")

    p = add_command(sub, "fk", cmd_fk, "TCP of joint states: the kinematic model and the twin side by side",
                    "Print the TCP position (m, base frame) of a joint state (one value per joint, base to tip) "
                    "from the robot's kinematic model, from a family's symbolic model (docs/kinematics.md) and "
                    "from the PyBullet twin. Given one FILE (or '-' for stdin) instead, of many joint states at "
                    "once: one per line, values separated by commas or spaces, an optional header line, '#' "
                    "comments; it prints a CSV of the robot's joint names, x,y,z (the model), "
                    "twin_x,twin_y,twin_z and collides (the robot's own links, no scene).")
    p.add_argument("q", nargs="+", metavar="Q",
                   help="joint values, one per joint, base to tip (rad, or m for a linear axis); or one FILE or "
                   "'-' of many joint states")
    add_json_arg(p)

    p = add_command(sub, "check", cmd_check, "collision self-test of the twin",
                    "Load the twin in headless PyBullet and run its collision self-test: the home pose is free, "
                    "every link pair is checked or allowed to touch, shapes are primitives.", scene=True)
    p.add_argument("--samples", type=int_range(1, 1_000_000), default=2000,
                   help="random states to sample (default 2000, at most 1000000)")
    add_json_arg(p, "the checks")

    p = add_command(sub, "render", cmd_render, "render the twin to a PNG (headless)",
                    "Render the twin at a joint state with PyBullet's TinyRenderer; links in collision are red.",
                    scene=True)
    add_q_arg(p, "--q", what="joint state", default_text="home")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="PNG file to write")
    add_force_arg(p)
    p.add_argument("--size", default="640x480", metavar="WxH",
                   help=f"image size in pixels (default 640x480, at most {MAX_RENDER_SIDE} per side)")
    add_json_arg(p, "what was rendered")


def cmd_urdf(args) -> int:
    if args.json and not args.output:
        raise ArmtwinError("urdf --json reports the file it wrote; expected -o FILE (without -o the URDF "
                           "itself goes to stdout)")
    check_output(args, args.output, what="URDF")
    ps = robot_from_args(args)
    text = ps.urdf()
    if args.output:
        atomic_write(args.output, text)
        print(f"wrote {shown(args.output)} ({shown(ps.name)}, {len(text)} bytes)", file=sys.stderr)
        if args.json:
            import xml.etree.ElementTree as ET

            root = ET.fromstring(text.encode())
            print_json(json_report("urdf", ps, output=args.output, bytes=len(text.encode()),
                                   urdf_sha256=ps.urdf_hash(),
                                   links=[el.get("name") for el in root.findall("link")],
                                   joints=[el.get("name") for el in root.findall("joint")], tcp_link=ps.model().tip))
    else:
        sys.stdout.write(text)
    return 0


def cmd_fk(args) -> int:
    from armtwin.twin import Twin

    ps = robot_from_args(args)
    values = _numbers(args.q)
    if values is None:
        if len(args.q) != 1:
            raise ArmtwinError(f"fk takes {ps.nq} joint values Q ... ({', '.join(ps.joint_names)}) or one file (or "
                               f"'-') of joint states; got {' '.join(args.q)[:80]!r}")
        return _fk_many(args, ps, args.q[0])
    for text, v in zip(args.q, values):
        if not np.isfinite(v):
            raise ArmtwinError(f"argument Q: expected a finite number; got {text!r}")
    q = ps.check_q(values, what="Q")
    model = ps.model().tcp(q)
    rows = [("model", model)]
    if ps.kind == "family":
        rows.append(("symbolic", ps.tcp(q)))
    with Twin(ps, None) as twin:
        bullet = twin.tcp(q)
    rows.append(("twin", bullet))
    diff = float(max(np.abs(a - b).max() for _, a in rows for _, b in rows))
    if args.json:
        extra = {"tcp_symbolic_m": rows[1][1]} if ps.kind == "family" else {}
        print_json(json_report("fk", ps, q=q, tcp_model_m=model, **extra, tcp_twin_m=bullet,
                               max_abs_difference_m=diff))
        return 0
    print(f"{describe(ps)} at q = " + ", ".join(f"{shown(n)} {v:g} {u}" for n, v, u in zip(ps.joint_names, q, ps.units)))
    print(f"{'':10s}{'x [m]':>12s}{'y [m]':>12s}{'z [m]':>12s}")
    for label, v in rows:
        print(f"{label:10s}" + "".join(f"{c:12.6f}" for c in v))
    print(f"max |difference| {diff:.2e} m")
    return 0


def describe(ps) -> str:
    """``name (family rrr)`` or ``name (URDF, 7 joints: base -> tip)``."""
    if ps.kind == "family":
        return f"{shown(ps.name)} ({ps.family.name})"
    m = ps.model()
    return f"{shown(ps.name)} (URDF, {ps.nq} joints: {shown(m.base)} -> {shown(m.tip)})"


#: the most joint states ``fk ROBOT FILE`` reads (one twin query each)
MAX_FK_STATES = 10_000_000


def read_states(source: str, ps) -> np.ndarray:
    """Joint states from a CSV file or ``-`` (stdin): one per line, values separated by commas or
    spaces, an optional header line, ``#`` comments; each checked against ``ps`` (count, limits)."""
    import re

    if source == "-":
        lines, where = sys.stdin.read().splitlines(), "stdin"
    else:
        require_file(source, "joint-states file")
        with open(source, encoding="utf-8", errors="replace") as f:
            lines, where = f.read().splitlines(), source
    n = ps.nq
    rows: list[np.ndarray] = []
    first = True
    for k, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = [t for t in re.split(r"[,\s]+", text) if t]
        try:
            values = [float(t) for t in parts]
        except ValueError:
            if first:                       # a header line (the joint names, or the older q1..qn)
                first = False
                continue
            raise ArmtwinError(f"{where} line {k}: expected {n} numbers (base to tip); got {text[:80]!r}") from None
        first = False
        rows.append(ps.check_q(values, what=f"{where} line {k}"))
        if len(rows) > MAX_FK_STATES:
            raise ArmtwinError(f"{where}: more than {MAX_FK_STATES} joint states; expected at most that many")
    if not rows:
        raise ArmtwinError(f"{where} holds no joint state; expected lines of {n} numbers (base to tip)")
    return np.vstack(rows)


def _numbers(texts: list[str]) -> list[float] | None:
    """``texts`` as numbers (non-finite ones included: check_q names them), or None if one is not."""
    try:
        return [float(t) for t in texts]
    except ValueError:
        return None


def _fk_many(args, ps, source: str) -> int:
    """``fk ROBOT FILE``: every state's TCP from the model and the twin, as CSV (or JSON)."""
    from armtwin.twin import Twin

    Q = read_states(source, ps)
    sym = ps.tcp(Q)
    with Twin(ps, None) as twin:
        collides, bullet = twin.check_batch(Q)
    diff = float(np.abs(bullet - sym).max())
    if args.json:
        print_json(json_report("fk", ps, states=len(Q), q=Q, tcp_symbolic_m=sym, tcp_twin_m=bullet,
                               collides=collides, max_abs_difference_m=diff))
        return 0
    names = list(ps.joint_names)
    out = [",".join(names + ["x", "y", "z", "twin_x", "twin_y", "twin_z", "collides"])]
    out += [",".join([*(f"{v:.9g}" for v in q), *(f"{v:.9g}" for v in a), *(f"{v:.9g}" for v in b), str(int(c))])
            for q, a, b, c in zip(Q, sym, bullet, collides)]
    sys.stdout.write("\n".join(out) + "\n")
    sys.stderr.write(f"{len(Q)} joint states of {ps.name} (m, base frame; collides: in the robot's own "
                     f"geometry, no scene); max |model - twin| {diff:.2e} m\n")
    return 0


def cmd_check(args) -> int:
    from armtwin.twin import Twin
    from armtwin.twin.selftest import self_test

    ps = robot_from_args(args)
    scene = scene_from_args(args, ps)
    with Twin(ps, scene) as twin:
        results = self_test(twin, samples=args.samples)
    failed = [r for r in results if not r.ok]
    if args.json:
        print_json(json_report("check", ps, scene=scene.name, obstacles=len(scene.obstacles),
                               ground_z_m=scene.ground_z, samples=args.samples, ok=not failed,
                               touching_pairs=[list(p) for p in twin.touching_pairs],
                               checks=[{"name": r.name, "ok": bool(r.ok), "detail": r.detail} for r in results]))
        return 1 if failed else 0
    print(f"{describe(ps)} in scene {shown(scene.name)}: {len(scene.obstacles)} obstacles"
          + (f" + ground at z = {scene.ground_z:g} m" if scene.ground_z is not None else ""))
    if twin.touching_pairs:
        from xml.sax.saxutils import quoteattr

        print("  link pairs in contact at every sampled pose, excluded from the checks (an SRDF would list them):")
        for a, b in twin.touching_pairs:
            print(f'    <disable_collisions link1={quoteattr(a)} link2={quoteattr(b)} reason="Always"/>')
    for r in results:
        print(f"  [{'ok' if r.ok else 'FAIL'}] {shown(r.name)}: {shown(r.detail)}")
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
    q = joint_state(ps, args.q, "--q")
    q = ps.home if q is None else q
    scene = scene_from_args(args, ps)
    with Twin(ps, scene) as twin:
        rgb = twin.render(q, width=w, height=h)
        hits = twin.contacts()
    save_png(rgb, args.output)
    if args.json:
        print_json(json_report("render", ps, output=args.output, width=w, height=h, scene=scene.name, q=q,
                               tcp_m=ps.tcp(q), collision=bool(hits), contacts=[list(map(str, c)) for c in hits]))
    print(f"wrote {shown(args.output)} ({w}x{h}); TCP {fmt_vec(ps.tcp(q))} m; "
          + (f"in collision: {hits}" if hits else "collision-free"), file=sys.stderr)
    return 0
