"""Motion proof benchmark (issue 25): how tight the proof is, that it never lets a touching move
through, and what it costs, against the proof as it was (a baseline commit, filled in the same
run from a ``git archive`` of it).

For hebi-rrr and makeblock-rrp, each in its default scene and in two scenes with thin walls
(0.2-1 mm plates and shelves), on the train command's default grid (24 bins per joint):

- refused moves: moves between free states the proof marks colliding, and the share of them a
  dense check finds clear (300 samples per move, the twin's own clearance: a move touches when a
  sample's clearance is <= 0; goal: under 10 %);
- free dead-end states (free, no move to a free neighbour), and how many of them are truly
  enclosed (every move leads into a colliding state or touches when sampled densely);
- tunnelling: free moves re-sampled densely (300 samples, half of them starting within 2 cm of
  something) that touch (must be 0);
- fill time (CPU seconds of the fill process, best of the repeats) against the baseline's, on
  those grids and on the large ones of ``benchmarks/bench_planning.py`` (hebi-rrr 100^3,
  makeblock-rrp 164 x 164 x 60). The whole ``train`` against the naive loop is
  ``python benchmarks/bench_planning.py --tables``.

Run: python benchmarks/bench_motion_proof.py [--quick] [--baseline REV] [--moves N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from armtwin.rl import Grid
from armtwin.twin import Twin, load_scene
from armtwin.twin.clearance import Clearance
from armtwin.urdf import load_robot

#: main before the tight motion proof (issue 25) and the thin solids (issue 19)
BASELINE = "0254859"
ROOT = Path(__file__).resolve().parent.parent

THIN = {
    "hebi-rrr": {
        "thin-walls-a": [("wall-1mm", (0.25, 0.001, 0.3), (0.28, 0.0, 0.15), 0.6),
                         ("wall-0.2mm", (0.2, 0.0002, 0.3), (-0.05, -0.3, 0.15), 0.2)],
        "thin-walls-b": [("shelf-0.5mm", (0.2, 0.2, 0.0005), (0.25, 0.15, 0.12), 0.0),
                         ("divider-1mm", (0.001, 0.2, 0.25), (0.2, -0.2, 0.125), 0.3)],
    },
    "makeblock-rrp": {
        "thin-walls-a": [("wall-1mm", (0.12, 0.001, 0.08), (0.15, 0.0, -0.08), 0.3),
                         ("wall-0.2mm", (0.1, 0.0002, 0.08), (0.05, 0.13, -0.08), -0.4)],
        "thin-walls-b": [("shelf-0.5mm", (0.1, 0.1, 0.0005), (0.14, -0.08, -0.09), 0.0),
                         ("divider-1mm", (0.001, 0.12, 0.08), (0.12, 0.08, -0.08), 0.0)],
    },
}
GROUND = {"hebi-rrr": 0.0, "makeblock-rrp": -0.12}

_FILL = """
import json, sys, time
import numpy as np
from armtwin.rl import Grid, build_table
from armtwin.twin import Twin, load_scene
from armtwin.urdf import load_robot
robot, scene, bins, repeats, out = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
ps = load_robot(robot)
try:
    twin = Twin(ps, load_scene(scene, family=ps.family.name))
    grid = Grid.for_robot(ps, bins if isinstance(bins, int) else tuple(bins))
    build_table(twin, Grid.for_robot(ps, 6), cache_dir=False, workers=1)          # imports and caches warm
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        table = build_table(twin, grid, cache_dir=False, workers=1)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    np.savez(out, collides=table.collides, motion_up=table.motion_up, cpu=min(cpu), wall=min(wall),
             meta=json.dumps(table.meta))
except Exception as exc:
    print(f"{type(exc).__name__}: {exc}")
    sys.exit(3)
"""


def scene_toml(robot: str, name: str) -> str:
    lines = [f'name = "{name}"', "[ground]", f"z = {GROUND[robot]}"]
    for ob, size, pos, yaw in THIN[robot][name]:
        lines += ["[[obstacle]]", f'name = "{ob}"', 'shape = "box"', f"size = {list(size)}", f"position = {list(pos)}",
                  f"rpy = [0.0, 0.0, {yaw}]"]
    return "\n".join(lines) + "\n"


def baseline_tree(rev: str, folder: str) -> str:
    """The baseline commit's files in ``folder`` (git archive; no checkout is touched)."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", folder], input=archive, check=True)
    return folder


def fill(tree: str, robot: str, scene: str, bins, repeats: int, tmp: str):
    """A fill by the code in ``tree``, in a fresh process: (collides, motion_up, cpu s, wall s,
    meta), or the line the fill refused with."""
    out = os.path.join(tmp, f"fill-{os.getpid()}-{time.perf_counter_ns()}.npz")
    env = dict(os.environ, PYTHONPATH=tree, PYTHONDONTWRITEBYTECODE="1", XDG_CACHE_HOME=os.path.join(tmp, "cache"))
    p = subprocess.run([sys.executable, "-c", _FILL, robot, scene, json.dumps(bins), str(repeats), out], env=env,
                       capture_output=True, text=True, cwd=tree)       # -c puts the working folder first on the path
    if p.returncode != 0:
        return (p.stdout.strip() or p.stderr.strip().splitlines()[-1])
    with np.load(out) as z:
        return z["collides"], z["motion_up"], float(z["cpu"]), float(z["wall"]), json.loads(str(z["meta"]))


def _moves_of(grid, collides, motion_up, refused: bool):
    """(start state, joint) of the moves up between free states the proof refused (or proved)."""
    out = []
    strides = grid.strides()
    idx = grid.decode(np.arange(grid.n_states))
    for j in range(3):
        s = np.flatnonzero(idx[:, j] < grid.bins[j] - 1)
        s = s[~collides[s] & ~collides[s + strides[j]]]
        s = s[motion_up[s, j] == refused]
        out += [(int(x), j) for x in s]
    return out


class Dense:
    """The twin's clearance at ``samples`` interior states of a move (the ends are free)."""

    def __init__(self, twin, grid, samples: int = 300):
        self.clear = Clearance(twin)
        self.grid = grid
        self.t = np.linspace(0.0, 1.0, samples + 2)[1:-1, None]

    def touches(self, s: int, j: int) -> bool:
        q0 = self.grid.q(np.array([s]))[0]
        q1 = self.grid.q(np.array([s + int(self.grid.strides()[j])]))[0]
        return bool(self.clear(q0 + self.t * (q1 - q0), 1e-3).min() <= 0)


def dead_ends(grid, collides, motion_up, dense: Dense, limit: int = 200) -> tuple[int, int]:
    """(free states with no move to a free neighbour, how many of the first ``limit`` are truly
    enclosed: each of their moves leads into a colliding state or touches when sampled)."""
    S = grid.n_states
    strides = grid.strides()
    idx = grid.decode(np.arange(S))
    escape = np.zeros(S, dtype=bool)
    for j in range(3):
        s = np.flatnonzero(idx[:, j] < grid.bins[j] - 1)
        ok = ~collides[s] & ~collides[s + strides[j]] & ~motion_up[s, j]
        escape[s[ok]] = True
        escape[s[ok] + strides[j]] = True
    dead = np.flatnonzero(~collides & ~escape)
    enclosed = 0
    for x in dead[:limit]:
        moves = []
        for j in range(3):
            if idx[x, j] < grid.bins[j] - 1 and not collides[x + strides[j]]:
                moves.append((int(x), j))
            if idx[x, j] > 0 and not collides[x - strides[j]]:
                moves.append((int(x - strides[j]), j))
        enclosed += all(dense.touches(s, j) for s, j in moves)
    return len(dead), enclosed


def refused_clear(grid, collides, motion_up, dense: Dense, rng, limit: int) -> tuple[int, int, int]:
    """(refused moves, how many of up to ``limit`` of them were sampled, how many of those are clear)."""
    moves = _moves_of(grid, collides, motion_up, True)
    pick = rng.choice(len(moves), min(limit, len(moves)), replace=False) if moves else []
    clear = sum(not dense.touches(*moves[k]) for k in pick)
    return len(moves), len(pick), clear


def tunnelling(twin, grid, collides, motion_up, dense: Dense, rng, n: int) -> tuple[int, int]:
    """(free moves re-sampled, how many touch): half at random, half starting within 2 cm of something."""
    moves = _moves_of(grid, collides, motion_up, False)
    starts = grid.q(np.array([s for s, _ in moves]))
    c = Clearance(twin)(starts, 0.02)
    near = np.flatnonzero(c < 0.02)
    pick = np.concatenate([rng.choice(len(moves), min(n // 2, len(moves)), replace=False),
                           rng.choice(near, min(n - n // 2, len(near)), replace=False)]) if len(near) else \
        rng.choice(len(moves), min(n, len(moves)), replace=False)
    return len(pick), sum(dense.touches(*moves[k]) for k in pick)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="16 bins, fewer re-sampled moves, no large grids")
    ap.add_argument("--baseline", default=BASELINE, metavar="REV", help=f"the commit to compare with (default {BASELINE})")
    ap.add_argument("--moves", type=int, default=1000, help="free moves re-sampled per robot and scene")
    ap.add_argument("--repeats", type=int, default=3, help="fills per large grid and code (the best counts)")
    args = ap.parse_args()
    bins = 16 if args.quick else 24
    moves = 200 if args.quick else args.moves
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        old_dir = os.path.join(tmp, "baseline")
        os.makedirs(old_dir)
        old_tree = baseline_tree(args.baseline, old_dir)
        print(f"motion proof, {bins} bins per joint: now (this tree) against the baseline {args.baseline} (same run)")
        head = (f"{'robot':<14} {'scene':<13} {'code':<9} {'refused':>8} {'touch/unpr':>11} {'clear':>10} "
                f"{'dead ends':>10} {'enclosed':>9} {'tunnelled':>10} {'fill cpu s':>10}")
        print(head)
        for robot in ("hebi-rrr", "makeblock-rrp"):
            ps = load_robot(robot)
            for scene in ["default", *THIN[robot]]:
                path = scene
                if scene != "default":
                    path = os.path.join(tmp, f"{robot}-{scene}.toml")
                    Path(path).write_text(scene_toml(robot, scene))
                grid = Grid.for_robot(ps, bins)
                with Twin(ps, load_scene(path, family=ps.family.name)) as twin:
                    dense = Dense(twin, grid)
                    for code, tree in (("now", str(ROOT)), ("baseline", old_tree)):
                        res = fill(tree, robot, path, bins, 1, tmp)
                        if isinstance(res, str):
                            print(f"{robot:<14} {scene:<13} {code:<9} refused to fill: {res}")
                            continue
                        collides, motion_up, cpu, _, meta = res
                        n_ref, sampled, clear = refused_clear(grid, collides, motion_up, dense, rng, 300)
                        n_dead, enclosed = dead_ends(grid, collides, motion_up, dense)
                        split = meta.get("motion_refused")
                        split = f"{split['contact']}/{split['unproven']}" if split else "-"
                        share = f"{clear}/{sampled}" if sampled else "-"
                        tun = "-"
                        if code == "now":
                            checked, touched = tunnelling(twin, grid, collides, motion_up, dense, rng, moves)
                            tun = f"{touched}/{checked}"
                        print(f"{robot:<14} {scene:<13} {code:<9} {n_ref:>8} {split:>11} {share:>10} {n_dead:>10} "
                              f"{min(enclosed, n_dead):>9} {tun:>10} {cpu:>10.2f}")
                        sys.stdout.flush()
        if args.quick:
            return 0
        print()
        print(f"fill time on the large grids, default scenes (best of {args.repeats}; CPU s of the fill process)")
        print(f"{'robot':<14} {'bins':<12} {'baseline':>9} {'now':>9} {'ratio':>6}  refused now (touch/unproven), baseline")
        for robot, big in (("hebi-rrr", 100), ("makeblock-rrp", [164, 164, 60])):
            new = fill(str(ROOT), robot, "default", big, args.repeats, tmp)
            old = fill(old_tree, robot, "default", big, args.repeats, tmp)
            if isinstance(new, str) or isinstance(old, str):
                print(f"{robot:<14} failed: {new if isinstance(new, str) else old}")
                continue
            grid = Grid.for_robot(load_robot(robot), big if isinstance(big, int) else tuple(big))
            n_new = len(_moves_of(grid, new[0], new[1], True))
            n_old = len(_moves_of(grid, old[0], old[1], True))
            split = new[4]["motion_refused"]
            print(f"{robot:<14} {str(big):<12} {old[2]:>9.2f} {new[2]:>9.2f} {old[2] / new[2]:>6.2f}  "
                  f"{n_new} ({split['contact']}/{split['unproven']}), {n_old}; verdicts of the states "
                  f"{'identical' if np.array_equal(new[0], old[0]) else 'DIFFER'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
