"""Planning benchmark: prints figures, asserts identical verdicts; not a timed test.

(a) table fill: a naive loop (one process; per state reset the joints, performCollisionDetection,
    getContactPoints) vs build_table, at 64^3 and 100^3 states, default scene, same verdicts;
(b) value iteration, policy iteration (warm and cold where affordable) and the exact
    shortest-path planner at 8k, 262k and 1M states on the twin's tables;
(c) a new goal on a cached 262k table; peak planner memory (tracemalloc) in bytes per state;
(d) the planner rows: shortest path and value iteration at 1M states and a new goal on a
    cached 262k table, each against the previous algorithms (kept below as the reference) in the
    same run, with their results asserted equal; peak bytes per state;
(e) issue 13's table and file rows, each against its baseline measured in the same run:
    - the whole ``armtwin train hebi-rrr --bins 100`` process (a subprocess with a cold cache:
      imports, states, motion proof, plan, files) against the naive states-only loop over the
      same 1M states (same URDF and default scene, one process: reset the three joints,
      performCollisionDetection, getContactPoints, each contact confirmed);
    - the same for ``makeblock-rrp`` (the non-rotational fill) on its densest default grid (the
      demo's 41 x 41 x 15) with 4x the bins per joint: ``--bins 164 164 60``, 1.6M states;
    - the table the subprocess cached has the naive loop's verdicts, state by state, and a dense
      re-check of motions marked free (33 samples each, the twin's verdict) finds no collision;
    - the policy file at 1M states and the cache entry (size, load time) against what format 1
      and cache format 3 store for the same arrays (written in this run);
    - the peak RSS of that ``train`` process (the floor: a process importing the same modules).

Run: python benchmarks/bench_planning.py [--quick]
     python benchmarks/bench_planning.py --planners   # (d) only, tables from the default cache
     python benchmarks/bench_planning.py --tables     # (e) only: the whole train, files, cache, memory
"""

import argparse
import io
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc

import numpy as np

import pybullet as pb  # the naive baseline calls PyBullet directly

from armtwin.rl import (Grid, build_table, goal_states, outcomes, plan, policy_iteration, shortest_path,
                        value_iteration)
from armtwin.rl.planners import apply_backups
from armtwin.twin import CONTACT_TOLERANCE, Twin, confirmed, robot_scene
from armtwin.urdf import load_robot

GOALS = [(0.3, 0.0, 0.2), (0.15, 0.3, 0.15), (0.3, -0.1, 0.1)]


def naive_fill(twin, Q):
    c, rid = twin.client, twin.robot_id
    j = twin.movable
    out = np.zeros(len(Q), dtype=bool)
    for i, q in enumerate(Q):
        pb.resetJointState(rid, j[0], q[0], physicsClientId=c)
        pb.resetJointState(rid, j[1], q[1], physicsClientId=c)
        pb.resetJointState(rid, j[2], q[2], physicsClientId=c)
        pb.performCollisionDetection(physicsClientId=c)
        # each reported contact is confirmed by a fresh closest-point query: PyBullet's persistent
        # manifolds otherwise carry stale points over from the previous state (twin.confirmed)
        out[i] = any(pt[8] < -CONTACT_TOLERANCE and confirmed(pt, c)
                     for pt in pb.getContactPoints(bodyA=rid, physicsClientId=c))
    return out


def timed(fn, *a, **kw):
    t0 = time.perf_counter()
    r = fn(*a, **kw)
    return r, time.perf_counter() - t0


def peak(fn, *a, **kw):
    """(result, seconds, peak traced bytes): timed in a plain run, the peak from a second run
    under tracemalloc (which slows every allocation, so it would distort the time)."""
    r, dt = timed(fn, *a, **kw)
    return r, dt, peak_bytes(fn, *a, **kw)


def peak_bytes(fn, *a, **kw):
    tracemalloc.start()
    fn(*a, **kw)
    _, pk = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return pk


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="32^3 and 48^3 instead of 64^3 and 100^3")
    ap.add_argument("--tables", action="store_true", help="only (e): the whole train, files, cache and memory")
    ap.add_argument("--planners", action="store_true",
                    help="only (d), on 64^3 and 100^3 tables from the default cache ($XDG_CACHE_HOME/armtwin)")
    args = ap.parse_args()
    if args.tables:
        table_rows(args.quick)
        return
    ps = load_robot("hebi-rrr")
    scene = robot_scene("default", ps)
    if args.planners:
        with Twin(ps, scene) as twin:
            g64, g100 = Grid.for_robot(ps, 64), Grid.for_robot(ps, 100)
            planner_rows(build_table(twin, g100), build_table(twin, g64), lambda: build_table(twin, g64))
        return
    sizes = (32, 48) if args.quick else (64, 100)
    tables = {}
    print("(a) table fill, default scene, hebi-rrr, 2 cores")
    print(f"{'states':>9} {'naive s':>9} {'fill s':>8} {'ratio':>6} {'twin checks':>12} {'full fill s':>12}  verdicts")
    cache_dir = tempfile.TemporaryDirectory()
    cache = cache_dir.name
    with Twin(ps, scene) as twin:
        for n in sizes:
            grid = Grid.for_robot(ps, n)
            Q = grid.q(np.arange(grid.n_states))
            ref, t_naive = timed(naive_fill, twin, Q)
            tab, t_fill = timed(build_table, twin, grid, cache_dir=False, motions=False)
            assert np.array_equal(ref, tab.collides), "fill and naive loop disagree"
            full, t_full = timed(build_table, twin, grid, cache_dir=cache)
            assert np.array_equal(ref, full.collides)
            tables[grid.n_states] = full
            print(f"{grid.n_states:>9} {t_naive:>9.2f} {t_fill:>8.2f} {t_naive / t_fill:>6.1f} "
                  f"{tab.meta['twin_checks']:>12} {t_full:>12.2f}  identical "
                  f"({int(ref.sum())} colliding; full fill adds motions: {full.meta['twin_checks']} checks)")
        small = Grid.for_robot(ps, 20)
        tables[small.n_states] = build_table(twin, small, cache_dir=cache)
        # (c) new goal on a cached table
        g64 = Grid.for_robot(ps, sizes[0])
        _, t_load = timed(build_table, twin, g64, cache_dir=cache)
    print()
    print("(b) planners (shortest = exact BFS; policy = warm start from it; cold = from all zeros)")
    print(f"{'states':>9} {'planner':>9} {'seconds':>8} {'iters':>6} {'peak B/state':>13} {'max |dV|':>9}")
    for S in sorted(tables):
        tab = tables[S]
        out = outcomes(tab, goal_states(tab, GOALS[0], 0.03))
        ref = None
        for name in ("shortest", "value", "policy", "cold"):
            if name == "cold" and S > 300_000:
                continue
            if name == "cold":
                fn = lambda: policy_iteration(tab.next_state, out, init_policy="zeros")
            else:
                fn = lambda name=name: plan(name, tab.next_state, out)
            plan(name if name != "cold" else "shortest", tab.next_state, out)   # warm the per-array caches
            r, dt, pk = peak(fn)
            ref = r.value if ref is None else ref
            print(f"{S:>9} {name:>9} {dt:>8.3f} {r.iterations:>6} {pk / S:>13.1f} {np.abs(r.value - ref).max():>9.1e}")
    print()
    tab = tables[g64.n_states]
    print(f"(c) new goal on the cached {tab.n_states} table (load {t_load:.3f} s, once):")
    for goal in GOALS:
        t0 = time.perf_counter()
        out = outcomes(tab, goal_states(tab, goal, 0.03))
        r = plan("shortest", tab.next_state, out)
        dt = time.perf_counter() - t0
        print(f"    goal {goal}: {dt * 1000:.1f} ms (goal set + outcomes + shortest path), "
              f"reachable from {int((r.value > 0).sum())} states")
    print()
    with Twin(ps, scene) as twin:
        planner_rows(tables[max(tables)], tab, lambda: build_table(twin, g64, cache_dir=cache))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"process peak RSS {rss:.0f} MB")
    print()
    table_rows(args.quick)
    cache_dir.cleanup()


# -- (d) the planners against the previous algorithms -----------------------------------
# The reference is the planner code as it was before the sparse-arithmetic rewrite (grid tables only: symmetric
# predecessors, full-row Q gathers, dense goal set), kept here so every run measures both.
def _ref_q_rows(rows, next_state, outcome, V, rewards, gamma):
    ns, oc = next_state[rows], outcome[rows]
    rs, rf, rn = rewards
    q = np.where(oc == 1, rs, np.where(oc == -1, rf, rn))
    q += gamma * np.where(oc == 0, V[ns], 0.0)
    return q


def _ref_greedy(next_state, outcome, V, rewards, gamma):
    S = next_state.shape[0]
    policy = np.empty(S, dtype=np.int8)
    for start in range(0, S, 1 << 16):
        sl = slice(start, min(S, start + (1 << 16)))
        policy[sl] = np.argmax(_ref_q_rows(sl, next_state, outcome, V, rewards, gamma), axis=1)
    return policy


_REF_CHECKED: dict = {}


class _RefPreds:
    """Edges into a set of states of a symmetric grid table: (next(F, b), b ^ 1). Like the
    previous planners, it checks the table (range, symmetry) once per array."""

    def __init__(self, next_state, outcome):
        if outcome.min() < -1 or outcome.max() > 1:
            raise ValueError("bad outcome")
        if _REF_CHECKED.get(id(next_state)) is not next_state:
            S, A = next_state.shape
            assert next_state.min() >= 0 and next_state.max() < S
            opp = np.arange(A) ^ 1
            for start in range(0, S, 1 << 16):
                ns = next_state[start:start + (1 << 16)]
                own = np.arange(start, start + len(ns))[:, None]
                assert np.all((next_state[ns, opp[None, :]] == own) | (ns == own)), "not a grid table"
            _REF_CHECKED[id(next_state)] = next_state
        self.next_state = next_state
        self.scratch = np.zeros(next_state.shape[0], dtype=np.int32)
        self.flip = (np.arange(next_state.shape[1]) ^ 1).astype(np.int8)

    def first(self, u):
        pos = np.arange(u.size, dtype=np.int32)
        self.scratch[u] = pos
        return self.scratch[u] == pos

    def edges(self, F, stays=True):
        A = self.next_state.shape[1]
        u = self.next_state[F].ravel()
        a = np.tile(self.flip, F.size)
        if stays:
            stay = u == np.repeat(F, A)
            a[stay] = np.tile(np.arange(A, dtype=np.int8), F.size)[stay]
        return u, a


def ref_value_iteration(next_state, outcome, rewards=(1.0, -1.0, 0.0), gamma=0.95, tol=1e-10):
    S = next_state.shape[0]
    preds = _RefPreds(next_state, outcome)
    V = np.zeros(S)
    newV = np.empty(S)
    for start in range(0, S, 1 << 16):
        sl = slice(start, min(S, start + (1 << 16)))
        newV[sl] = _ref_q_rows(sl, next_state, outcome, V, rewards, gamma).max(axis=1)
    changed = np.flatnonzero(newV != V).astype(np.int32)
    delta, V, sweeps = float(np.abs(newV).max()), newV, 1
    while delta > tol and changed.size:
        u, a = preds.edges(changed)
        u = u[outcome[u, a] == 0]
        cand = u[preds.first(u)]
        nv = _ref_q_rows(cand, next_state, outcome, V, rewards, gamma).max(axis=1)
        changed, delta = apply_backups(V, cand, nv)   # the update step is the same in both
        sweeps += 1
    return _ref_greedy(next_state, outcome, V, rewards, gamma), V, sweeps


def ref_shortest_path(next_state, outcome, rs=1.0, rf=-1.0, gamma=0.95):
    S, A = next_state.shape
    preds = _RefPreds(next_state, outcome)
    dist = np.full(S, -1, dtype=np.int32)
    policy = np.zeros(S, dtype=np.int8)
    idx = np.flatnonzero(outcome.ravel() == 1)
    rows, cols = np.divmod(idx, A)
    keep = np.ones(rows.size, dtype=bool)
    keep[1:] = rows[1:] != rows[:-1]
    F = rows[keep].astype(np.int32)
    dist[F], policy[F] = 1, cols[keep]
    d = 1
    while F.size:
        u, a = preds.edges(F, stays=False)
        ok = dist[u] < 0
        u, a = u[ok], a[ok]
        ok = outcome[u, a] == 0
        u, a = u[ok], a[ok]
        keep = preds.first(u)
        F = u[keep]
        d += 1
        dist[F], policy[F] = d, a[keep]
    value = np.zeros(S)
    reach = dist > 0
    value[reach] = (rs * gamma ** np.arange(d, dtype=np.float64))[dist[reach] - 1]
    U = np.flatnonzero(~reach).astype(np.int32)
    open_ = np.ones(U.size, dtype=bool)
    k = 0
    while U.size:
        k += 1
        idx = np.flatnonzero(open_)
        found = []
        for start in range(0, idx.size, 1 << 16):
            part = idx[start:start + (1 << 16)]
            rows = U[part]
            ns, neutral = next_state[rows], outcome[rows] == 0
            done = np.all(~neutral | (dist[ns] < -1), axis=1)
            if not done.any():
                continue
            if k == 1:
                policy[rows[done]] = np.argmax(outcome[rows[done]] == -1, axis=1)
            else:
                policy[rows[done]] = np.argmax(neutral[done] & (dist[ns[done]] == -k), axis=1)
            found.append(part[done])
        if not found:
            break
        new = np.concatenate(found)
        dist[U[new]] = -(k + 1)
        open_[new] = False
        value[U[new]] = rf * gamma ** (k - 1)
    safe = U[np.flatnonzero(open_)]
    if safe.size:
        pick = (outcome[safe] == 0) & (dist[next_state[safe]] == -1)
        policy[safe] = np.argmax(pick, axis=1)
    return policy, value, d - 1


def ref_goal_states(table, goal, tolerance):
    d2 = np.sum((table.tcp - np.asarray(goal, dtype=np.float64).astype(np.float32)) ** 2, axis=1)
    return (d2 <= np.float32(tolerance) ** 2) & ~table.collides


def _best_of(n, fn):
    out, best = timed(fn)
    for _ in range(n - 1):
        out, dt = timed(fn)
        best = min(best, dt)
    return out, best


def _attains_optimum(policy, next_state, outcome, value, gamma=0.95):
    """Every state's action is optimal for ``value`` (to 1e-12) under the default rewards."""
    q = _ref_q_rows(slice(None), next_state, outcome, value, (1.0, -1.0, 0.0), gamma)
    return bool(np.all(q[np.arange(len(policy)), policy] >= q.max(axis=1) - 1e-12))


def planner_rows(big, mid, load_mid, repeats=5):
    """Issue 13's planner rows, each as previous algorithm / now measured here, results asserted.

    ``big``: the 1M-state table; ``mid``: a 262k-state table; ``load_mid()`` loads the latter
    from the disk cache again (a fresh Table, as a new process would have it)."""
    print(f"(d) planners against the previous algorithms (best of {repeats}; ratio = previous / now)")
    print(f"{'figure':<44} {'previous':>9} {'now':>9} {'ratio':>6} {'target':>8}  results")
    row = "{:<44} {:>9} {:>9} {:>6.1f} {:>8}  {}"
    S = big.n_states
    out = outcomes(big, goal_states(big, GOALS[0], 0.03))
    ns = big.next_state
    shortest_path(ns, out)                                 # per-array facts, once per table
    old_sp, t_old = _best_of(repeats, lambda: ref_shortest_path(ns, out))
    sp, t_new = _best_of(repeats, lambda: shortest_path(ns, out))
    assert np.abs(sp.value - old_sp[1]).max() <= 1e-15 and sp.iterations == old_sp[2]
    assert _attains_optimum(sp.policy, ns, out, sp.value) and _attains_optimum(old_sp[0], ns, out, sp.value)
    print(row.format(f"exact shortest path, {S} states (s)", f"{t_old:.3f}", f"{t_new:.3f}", t_old / t_new,
                     "<= 0.2", f"values within 1e-15, {sp.iterations} layers, both policies optimal"))
    old_vi, t_old = _best_of(repeats, lambda: ref_value_iteration(ns, out))
    vi, t_new = _best_of(repeats, lambda: value_iteration(ns, out, tol=1e-10))
    assert np.array_equal(vi.value, old_vi[1]) and vi.iterations == old_vi[2]
    assert np.array_equal(vi.policy, old_vi[0])
    assert np.array_equal(vi.value, sp.value) and np.array_equal(vi.policy, sp.policy)
    print(row.format(f"value iteration tol 1e-10, {S} states (s)", f"{t_old:.3f}", f"{t_new:.3f}", t_old / t_new,
                     "<= 0.5", f"identical values, policy, {vi.iterations} sweeps; = shortest path"))
    pi, t_pi = _best_of(repeats, lambda: policy_iteration(ns, out))
    assert np.abs(pi.value - sp.value).max() <= 1e-12 and np.array_equal(pi.policy, sp.policy)
    print(f"    policy iteration (warm start) {t_pi:.3f} s, {pi.iterations} evaluation, its values within 1e-12")
    for name, fn in (("shortest", lambda: ref_shortest_path(ns, out)),
                     ("value", lambda: ref_value_iteration(ns, out))):
        pk = peak_bytes(fn)
        pk_new = peak_bytes(lambda name=name: plan(name, ns, out))
        print(f"    peak {name:<8} {pk / S:5.1f} B/state before, {pk_new / S:5.1f} now (limit 40)")
        assert pk_new / S <= 40
    pk_pi = peak_bytes(lambda: policy_iteration(ns, out))
    print(f"    peak policy   {pk_pi / S:5.1f} B/state now")

    def old_goal(tab, goal):
        m = ref_goal_states(tab, goal, 0.03)
        return m, ref_shortest_path(tab.next_state, outcomes(tab, m))

    def new_goal(tab, goal):
        m = goal_states(tab, goal, 0.03)
        return m, shortest_path(tab.next_state, outcomes(tab, m))

    fresh, t_load = timed(load_mid)
    (m, r), t_first = timed(new_goal, fresh, GOALS[0])
    old_first, t_old_first = timed(old_goal, load_mid(), GOALS[0])
    times_old, times_new = [], []
    for rep in range(repeats):
        for goal in GOALS:
            (m_old, (p_old, v_old, _)), dt_old = timed(old_goal, mid, goal)
            (m, r), dt = timed(new_goal, mid, goal)
            assert np.array_equal(m, m_old) and np.abs(r.value - v_old).max() <= 1e-15
            if rep == 0:
                out_mid = outcomes(mid, m)
                assert _attains_optimum(r.policy, mid.next_state, out_mid, r.value)
                assert _attains_optimum(p_old, mid.next_state, out_mid, r.value)
            times_old.append(dt_old)
            times_new.append(dt)
    t_old, t_new = float(np.median(times_old)), float(np.median(times_new))
    print(row.format(f"new goal, cached {mid.n_states} table (ms)", f"{t_old * 1e3:.1f}", f"{t_new * 1e3:.1f}",
                     t_old / t_new, "<= 20", f"median of {len(times_new)} (fastest {min(times_old) * 1e3:.1f} / "
                     f"{min(times_new) * 1e3:.1f}): goal set + outcomes + shortest path; same goal sets, "
                     "values within 1e-15, both policies optimal"))
    print(f"    first goal on a freshly loaded table (load {t_load * 1e3:.0f} ms, not counted): "
          f"{t_old_first * 1e3:.1f} ms before, {t_first * 1e3:.1f} ms now (per-table facts built once)")


# -- (e) issue 13: the whole train, files, cache and memory ----------------------------------------
TRAIN_GOALS = {"hebi-rrr": (0.3, 0.0, 0.2), "makeblock-rrp": (0.17, 0.05, -0.09)}


# A child's ru_maxrss starts at its parent's resident size when it forks (Linux carries the
# forked image's high-water mark over exec), so the measured process is started by this small
# launcher: its own fork is tiny, and it reports the child's peak (KB) on its stderr's last line.
_LAUNCH = ("import os, sys\npid = os.fork()\nif pid == 0:\n    os.execv(sys.executable, [sys.executable] + sys.argv[1:])\n"
           "_, status, usage = os.wait4(pid, 0)\nsys.stderr.write(f'\\nmaxrss {usage.ru_maxrss}\\n')\n"
           "sys.exit(os.waitstatus_to_exitcode(status))\n")


def _run_measured(argv, env=None):
    """(seconds, peak RSS MB, stdout, stderr) of ``python argv`` in a fresh process."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", _LAUNCH, *argv], env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    err, _, last = p.stderr.rstrip().rpartition("\n")
    if p.returncode != 0 or not last.startswith("maxrss "):
        raise SystemExit(f"{' '.join(argv)} failed ({p.returncode}): {p.stderr}")
    return dt, int(last.split()[1]) / 1024, p.stdout, err


def _train(robot, bins, cache, out):
    """``armtwin train`` in a fresh process with its own cache folder: (seconds, peak RSS MB,
    its JSON summary). The launcher adds a few ms to the time, against the target."""
    argv = ["-m", "armtwin", "train", robot, "--bins", *map(str, np.atleast_1d(bins)),
            "--goal", *map(str, TRAIN_GOALS[robot]), "-o", out, "--json"]
    dt, rss, out_text, _ = _run_measured(argv, env=dict(os.environ, XDG_CACHE_HOME=cache))
    return dt, rss, json.loads(out_text)


def _floor_rss():
    return _run_measured(["-c", "import armtwin.cli, armtwin.rl.table, armtwin.twin.twin, armtwin.rl.planners"])[1]


def _dense_recheck(twin, table, n_motions=3000, samples=33, seed=0):
    """Motions marked free, half of them next to a colliding move, re-sampled densely: the number
    that collide at some sample (must be 0) and how many were checked."""
    rng = np.random.default_rng(seed)
    grid = table.grid
    ns, bad = table.next_state, table.motion_collides
    own = np.arange(grid.n_states)[:, None]
    free = ~bad & (ns != own)
    s_free, a_free = np.nonzero(free)
    borderline = free & (bad.any(axis=1) | table.collides[ns].any(axis=1))[:, None]
    s_b, a_b = np.nonzero(borderline)
    pick = rng.choice(len(s_free), n_motions // 2, replace=False)
    pick_b = rng.choice(len(s_b), min(len(s_b), n_motions - len(pick)), replace=False)
    s = np.concatenate([s_free[pick], s_b[pick_b]])
    a = np.concatenate([a_free[pick], a_b[pick_b]])
    t = np.linspace(0.0, 1.0, samples)
    q0, q1 = grid.q(s), grid.q(ns[s, a])
    dense = (q0[:, None, :] + t[None, :, None] * (q1 - q0)[:, None, :]).reshape(-1, 3)
    hit = twin.check_batch(dense)[0].reshape(len(s), samples)
    return int(hit.any(axis=1).sum()), len(s)


def _format1_size(pf, table):
    """Bytes a format-1 policy file held for the same table and plan (every array stored)."""
    buf = io.BytesIO()
    g = table.grid
    np.savez_compressed(buf, meta=np.array("{}"), ps_toml=np.array(pf.ps_toml), scene_toml=np.array(""),
                        lower=g.lower, upper=g.upper, bins=g.bins, goal=pf.goal, collides=table.collides,
                        next_state=table.next_state, outcome=np.asarray(pf.outcome, np.int8), tcp=table.tcp,
                        motion_collides=table.motion_collides, policy=pf.policy, value=pf.value)
    return len(buf.getvalue())


def _cache3(path, table):
    """Write a cache entry of format 3 (booleans and TCPs as arrays) for the same table."""
    buf = io.BytesIO()
    np.savez(buf, key=np.array(table.key), meta=np.array(json.dumps(table.meta)), collides=table.collides,
             motion_collides=table.motion_collides, tcp=table.tcp)
    with open(path, "wb") as fh:
        fh.write(buf.getvalue())


def _load_cache3(path, grid):
    from armtwin.rl import Table

    with np.load(path, allow_pickle=False) as z:
        return Table(grid, grid.next_states(), z["collides"], z["motion_collides"], z["tcp"], key=str(z["key"]),
                     meta=json.loads(str(z["meta"])))


def table_rows(quick=False):
    from armtwin.rl.cache import cache_path, load_cached, table_key
    from armtwin.rl.derive import grid_tcp
    from armtwin.rl.policy_io import load_policy

    row = "{:<52} {:>12} {:>12} {:>7} {:>9}  {}"
    print("(e) issue 13: the whole train, files, cache and memory; each ratio against a baseline of this run")
    print(row.format("figure", "baseline", "now", "ratio", "target", "checks"))
    cases = [("hebi-rrr", 48 if quick else 100, 3.0), ("makeblock-rrp", (41, 41, 15) if quick else (164, 164, 60), 2.0)]
    for robot, bins, target in cases:
        ps = load_robot(robot)
        scene = robot_scene("default", ps)
        grid = Grid.for_robot(ps, bins)
        with tempfile.TemporaryDirectory() as tmp, Twin(ps, scene) as twin:
            Q = grid.q(np.arange(grid.n_states))
            ref, t_naive = timed(naive_fill, twin, Q)
            del Q
            out = os.path.join(tmp, "policy.npz")
            t_train, rss, summary = _train(robot, bins, os.path.join(tmp, "cache"), out)
            cache = os.path.join(tmp, "cache", "armtwin")
            key = table_key(twin, grid)
            tab = load_cached(cache_path(cache, key), key, grid, lambda: grid_tcp(ps, grid))
            assert tab is not None, "the train process left no cache entry"
            assert np.array_equal(tab.collides, ref), "the cached table disagrees with the naive loop"
            hits, checked = _dense_recheck(twin, tab)
            assert hits == 0, f"{hits} motions marked free collide when re-sampled densely"
            print(row.format(f"whole train {robot} --bins {' '.join(map(str, np.atleast_1d(bins)))} (s; naive loop)",
                             f"{t_naive:.2f}", f"{t_train:.2f}",
                             f"{t_naive / t_train:.1f}", f">= {target:g}",
                             f"{grid.n_states} states, verdicts identical to the naive loop "
                             f"({int(ref.sum())} colliding); {checked} free motions re-sampled x33: none collide; "
                             f"table {summary['table_seconds']:.2f} s, plan {summary['plan_seconds']:.2f} s "
                             f"inside"))
            if robot != "hebi-rrr":
                continue
            pf = load_policy(out)
            size, size1 = os.path.getsize(out), _format1_size(pf, tab)
            print(row.format(f"policy file, {grid.n_states} states (MB; format 1)", f"{size1 / 1e6:.2f}",
                             f"{size / 1e6:.2f}", f"{size1 / size:.0f}", "<= 4 MB",
                             "the same table and plan; derived arrays equal the stored ones"))
            assert np.array_equal(pf.outcome, outcomes(tab, pf.goal_mask)) and np.array_equal(pf.tcp, tab.tcp)
            entry = cache_path(cache, tab.key)
            old = os.path.join(tmp, "entry3.npz")
            _cache3(old, tab)
            fn = lambda: grid_tcp(ps, grid)   # noqa: E731
            t_new = min(timed(load_cached, entry, tab.key, grid, fn)[1] for _ in range(5))
            t_old = min(timed(_load_cache3, old, grid)[1] for _ in range(5))
            e_new, e_old = os.path.getsize(entry), os.path.getsize(old)
            print(row.format(f"cache entry, {grid.n_states} states (MB; format 3)", f"{e_old / 1e6:.2f}",
                             f"{e_new / 1e6:.2f}", f"{e_old / e_new:.0f}", "<= 2 MB",
                             "packed verdicts and motion proof, sha256 checked"))
            print(row.format(f"cache entry load, {grid.n_states} states (ms; format 3)", f"{t_old * 1e3:.0f}",
                             f"{t_new * 1e3:.1f}", f"{t_old / t_new:.0f}", "<= 20 ms",
                             "best of 5; next states, motion verdicts and TCPs derived on first use"))
            derived = load_cached(entry, tab.key, grid, fn)
            assert derived is not None
            (_, t_tcp), (_, t_mot) = timed(lambda d=derived: d.tcp), timed(lambda d=derived: d.motion_collides)
            print(f"    first use after a load: TCPs {t_tcp * 1e3:.0f} ms, motion verdicts {t_mot * 1e3:.0f} ms, "
                  f"next states {timed(lambda d=derived: d.next_state)[1] * 1e3:.0f} ms")
            floor = _floor_rss()
            print(row.format(f"peak RSS of train, {grid.n_states} states (MB; imports)", f"{floor:.0f}",
                             f"{rss:.0f}", f"{rss / floor:.1f}x", "<= 300 MB", "the train process above (wait4)"))


if __name__ == "__main__":
    sys.exit(main())
