"""``armtwin demo --online``: the twin corrects itself while the arm works, with no campaign.

1. A "true" robot stands in for the real arm on the bridge's ``sim`` backend (virtual clock,
   feedback noise) with its tracker (:class:`~armtwin.bridge.SimTracker`: ``noise``, a fraction
   ``glitch_rate`` of 5 cm glitches, optionally a ``drift`` of a length). The twin's lengths are
   wrong by a few centimetres, as in the batch demo (:mod:`armtwin.workflows.correction`); pairs
   it puts in contact where the arm stands go unchecked until it is corrected.
2. The twin's table is filled and the arm runs its tasks: ``rounds`` visits of every target,
   each planned on the newest twin whose table is filled (:class:`~armtwin.workflows.live_plan.
   LivePlanner`), home at the end. A target the twin in use cannot reach freely is skipped in that
   round (its verdict is provisional while the twin is wrong).
3. Meanwhile :class:`~armtwin.workflows.self_correct.SelfCorrector` folds every tracker sample
   into the online estimate, writes a numbered corrected parameter set and URDF into the output
   folder and swaps the twin when the estimate has moved far enough, refills its table and the
   plans follow. The loop waits for that work at the cycle where it starts (the virtual clock
   makes the run reproducible).
4. For comparison, the batch campaign the offline demo runs (the all-zero pose and ``poses``
   D-optimal poses from the lattice) is measured on a second simulated arm with the same true
   lengths and noise, and identified (lstsq).
5. The report: the TCP error at every target visit over time, the largest TCP error of the twin in
   use over a lattice of free joint states, the parameter convergence (estimate ± std, the
   twin's values, the truth, the batch result), the swaps, the glitches injected and rejected and,
   with a drift, the lag the estimate follows it with; ``online.png`` (armtwin[plot]) and
   ``report.json`` in the output folder.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write

from .progress import Stages

#: samples of each history kept in the report (evenly spread)
HISTORY_POINTS = 600


def _initial_twin(twin_ps, scene, q0, stages):
    """The wrong twin, with the pairs it puts in contact where the arm stands unchecked (the arm
    is there: the wrong lengths' doing)."""
    from armtwin.twin import Twin

    twin = Twin(twin_ps, scene)
    pairs = twin.contacts(np.clip(q0, twin_ps.lower, twin_ps.upper))
    if not pairs:
        return twin, []
    twin.close()
    twin = Twin(twin_ps, scene, unchecked=pairs)
    names = ["-".join(p) for p in sorted(twin.unchecked_pairs)]
    stages.note(f"the initial twin puts the arm where it stands in contact ({', '.join(names)}); these pairs go "
                "unchecked until it is corrected")
    return twin, names


def _spread(rows: list, n: int = HISTORY_POINTS) -> list:
    if len(rows) <= n:
        return list(rows)
    return [rows[i] for i in np.linspace(0, len(rows) - 1, n).round().astype(int)]


def batch_campaign(true_ps, scene, grid_q, n_poses: int, *, p_design, noise: float, seed: int) -> dict:
    """The offline demo's campaign on a second simulated arm (the zero pose and ``n_poses``
    D-optimal poses among ``grid_q`` for the lengths ``p_design``: the twin's), identified with
    lstsq: its parameters and std."""
    from armtwin.bridge import SimBackend
    from armtwin.identify import identify, suggest_poses

    fam = true_ps.family
    picked = suggest_poses(fam, np.asarray(p_design, dtype=float), grid_q, n_poses)
    poses = np.vstack([np.zeros((1, fam.n_joints)), grid_q[picked]])
    sim = SimBackend(true_ps, scene, tcp_noise=noise, seed=seed + 1, realtime=False)
    sim.connect()
    try:
        tcp = []
        for q in poses:
            sim.write(q)
            for _ in range(100_000):
                sim.sleep(0.05)
                if np.abs(sim.q_true - np.clip(q, true_ps.lower, true_ps.upper)).max() < 1e-9:
                    break
            tcp.append(sim.measure_tcp())
    finally:
        sim.close()
    tcp_a = np.asarray(tcp)
    fit = identify(fam, poses, tcp_a, zero_x=float(tcp_a[0, 0]), method="lstsq")
    return {"parameters": dict(fit.parameters), "std": dict(fit.std), "poses": len(poses),
            "condition_number": float(fit.condition_number)}


def _lag(history, true_at, j: int, rate: float, t_from: float) -> float | None:
    """Seconds the estimate of parameter ``j`` trails a length drifting at ``rate`` m/s (mean over
    the history after ``t_from``)."""
    rows = [h for h in history if h["t"] >= t_from and h["p"] is not None]
    if not rows or rate == 0:
        return None
    d = [(true_at(h["t"])[j] - h["p"][j]) / rate for h in rows]
    return float(np.mean(d))


def _wrong_twin_errors(true_ps, twin, table, q0, targets, tol, planner) -> list:
    """What the wrong twin's plans would do: the true TCP's distance to each target at the end of
    the path planned to it on that twin (from where the arm stands, then target to target); None
    where that twin cannot plan it."""
    from .travel import path_to_target

    out, q = [], np.clip(np.asarray(q0, dtype=float), true_ps.lower, true_ps.upper)
    for target in targets:
        try:
            path, _ = path_to_target(table, twin, q, target, tol, planner=planner)
        except ArmtwinError:
            out.append(None)
            continue
        q = path[-1]
        out.append(float(np.linalg.norm(true_ps.family.fk(q, true_ps.p) - target)))
    return out


def run_online_demo(true_ps, twin_ps, scene, targets, bins, *, out, rounds: int = 3, poses: int = 12,
                    noise: float = 0.001, feedback_noise: float = 0.0005, glitch_rate: float = 0.02,
                    tracker_hz: float = 20.0, drift=None, forget: float = 1.0, gate_sigmas: float = 5.0,
                    swap_sigmas: float = 3.0, swap_tcp_m: float = 0.001, tolerance: float | None = None,
                    planner: str = "shortest", seed: int = 0, cache_dir=None, stages: Stages | None = None,
                    plot: bool = True) -> dict:
    """Run the online demo (module docstring); writes its files and ``report.json`` into ``out``
    and returns the report."""
    from armtwin.bridge import SafeArm, SimBackend, SimTracker
    from armtwin.rl import Grid
    from armtwin.twin import load_scene

    from .live_plan import Goal, LivePlanner
    from .self_correct import CorrectOptions, SelfCorrector
    from .travel import settle_tolerance

    if int(rounds) < 1:
        raise ArmtwinError(f"--rounds must be >= 1; got {rounds}")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArmtwinError(f"cannot create output folder {out}: {exc}") from None
    st = stages or Stages(total=4)
    fam = true_ps.family
    scene = load_scene(scene, family=fam.name)
    targets = [np.asarray(t, dtype=float) for t in targets]
    sim = SimBackend(true_ps, scene, tcp_noise=noise, feedback_noise=feedback_noise, seed=seed, realtime=False,
                     drift=drift, faults={"tcp_glitch_rate": float(glitch_rate)})
    sim.connect()
    corrector = None
    try:
        twin, unchecked = _initial_twin(twin_ps, scene, sim.read().q, st)
        grid = Grid.for_robot(twin_ps, bins[0] if len(bins) == 1 else tuple(bins))
        opts = CorrectOptions(forget=forget, gate_sigmas=gate_sigmas, swap_sigmas=swap_sigmas, swap_tcp_m=swap_tcp_m,
                              default_sigma=max(noise, 1e-4), out_dir=out, prefix=f"{true_ps.name}-corrected",
                              wait=True, cache_dir=cache_dir)
        corrector = SelfCorrector(twin_ps, scene, SimTracker(sim, rate_hz=tracker_hz), options=opts,
                                  log=st.note)
        swap = corrector.attach(twin)
        arm = SafeArm(sim, swap)
        tol = tolerance
        with st.stage("fill_initial", f"filling the initial twin's transition table ({grid.n_states} states)"):
            plan = LivePlanner(arm, corrector, grid, tolerance=tol or 0.01, planner=planner,
                               settle_tol=settle_tolerance(twin_ps, 0.0005), measure_tcp=sim.true_tcp,
                               skip_unreachable=True, cache_dir=cache_dir, log=st.note)
            plan.prepare()
            table = corrector.table(0, None)
            assert table is not None
            if tol is None:
                step = np.linalg.norm(table.tcp[table.next_state].astype(float) - table.tcp[:, None, :].astype(float),
                                      axis=2)
                tol = 0.5 * float(step[~table.collides].max())
                plan.tolerance = tol
        wrong = _wrong_twin_errors(true_ps, swap.current, table, sim.read().q, targets, tol, planner)
        order = [(r + 1, i + 1) for r in range(int(rounds)) for i in range(len(targets))]
        goals = [Goal("target", f"round {r}, target {i}", target=targets[i - 1], tolerance=tol) for r, i in order]
        goals.append(Goal("pose", "home", q=twin_ps.home))
        with st.stage("online", f"running {int(rounds)} rounds of {len(targets)} targets while the twin corrects "
                                "itself"):
            results = plan.run(goals)
        free_q = table.grid.q(np.flatnonzero(~table.collides))
        with st.stage("batch", f"the batch campaign for comparison ({poses} D-optimal poses and the zero pose)"):
            rng = np.random.default_rng(seed)
            cand = free_q[rng.choice(len(free_q), size=min(len(free_q), 4000), replace=False)]
            batch = batch_campaign(true_ps, scene, cand, poses, p_design=twin_ps.p, noise=noise, seed=seed)
        with st.stage("report", "writing the report"):
            report = _report(true_ps, twin_ps, scene, targets, grid, tol, int(rounds), sim, corrector,
                             list(zip(order, results)), batch, unchecked)
            report["tcp_error_wrong_twin_m"] = wrong
            # every command the safety layer sent was checked by exactly one loaded twin
            report["safety"] = {"commands": int(arm.stats.commands), "verdicts": int(swap.n_verdicts),
                                "faults": list(arm.stats.faults)}
            report["seconds"] = {k: round(v, 3) for k, v in st.seconds.items()}
            if plot:
                from armtwin.view.plots import plot_online

                plot_online(report, out / "online.png")
                report["files"]["picture"] = str(out / "online.png")
            report["files"]["report"] = str(out / "report.json")
            atomic_write(out / "report.json", json.dumps(report, indent=2) + "\n")
    finally:
        if corrector is not None:
            corrector.close()
        sim.close()
    return report


def _report(true_ps, twin_ps, scene, targets, grid, tol, rounds, sim, corrector, visited, batch, unchecked) -> dict:
    names = list(true_ps.family.param_names)
    summary = corrector.summary()

    def true_at(t):
        tl = sim.true_lengths(t)
        return np.array([tl[k] for k in names])

    rows = corrector.config_rows                       # (K, 3, n): the TCP error of any set is Y (p - p_true)
    history = []
    for h in corrector.history:
        tp = true_at(h["t"])
        err = rows @ (np.asarray(h["twin_p"]) - tp)
        history.append(dict(h, true_p=[float(v) for v in tp],
                            twin_tcp_error_m=float(np.max(np.linalg.norm(err, axis=-1)))))
    visits = []
    for (rnd, tgt), r in visited:
        visits.append({"round": rnd, "target": tgt, "t": r.t_end, "twin_version": r.version, "error_m": r.error_m,
                       "replans": r.replans, "skipped": r.skipped})
    first = [v["error_m"] for v in visits if v["round"] == 1]
    last = [v["error_m"] for v in visits if v["round"] == rounds]
    injected = np.asarray(sim.tcp_glitch_times, dtype=float)
    rejected = np.asarray(corrector.est.rls.rejected_t, dtype=float)
    caught = int(np.isin(np.round(injected, 6), np.round(rejected, 6)).sum())
    rates = {k: v for k, v in sim.drift.items() if v}
    lag = {}
    t_end = float(corrector.t_last)
    for k, rate in rates.items():
        value = _lag(corrector.history, true_at, names.index(k), rate, 0.5 * t_end)
        if value is not None:
            lag[k] = value
    final = corrector.twin_ps
    return {
        "robot": true_ps.name, "family": true_ps.family.name, "scene": scene.name, "online": True,
        "grid_bins": list(grid.shape), "n_states": int(grid.n_states), "tolerance_m": float(tol),
        "targets": [t.tolist() for t in targets], "rounds": rounds,
        "true": dict(true_ps.lengths), "true_end": sim.true_lengths(t_end), "drift_m_per_s": dict(sim.drift),
        "forget": corrector.opts.forget, "twin_initial": dict(twin_ps.lengths),
        "twin_final": dict(zip(names, map(float, final.p))), "twin_version": summary["twin_version"],
        "estimate": summary["parameters"], "std": summary["std"], "condition_number": summary["condition_number"],
        "batch": batch, "swaps": summary["swaps"], "visits": visits,
        "tcp_error_first_round_m": first, "tcp_error_last_round_m": last,
        "skipped_visits": sum(v["skipped"] is not None for v in visits), "unchecked_before": unchecked,
        "observations": summary["observations"], "outliers": summary["outliers"],
        "glitches": {"injected": int(len(injected)), "rejected": int(len(rejected)), "rejected_glitches": caught},
        "drift_lag_s": lag, "verdicts_per_twin": summary["verdicts_per_twin"],
        "refills": summary["refills"], "history": _spread(history), "duration_s": t_end,
        "files": {"corrected": [s["params"] for s in summary["swaps"]] + [s["urdf"] for s in summary["swaps"]]},
    }


def text_report(r: dict) -> str:
    """The online demo's report as text."""
    names = list(r["true"])
    est, std, batch = r["estimate"] or {}, r["std"] or {}, r["batch"]
    lines = [f"armtwin demo --online: {r['robot']} ({r['family']}), scene {r['scene']}, grid {r['grid_bins']}, "
             f"{r['rounds']} rounds of {len(r['targets'])} targets in {r['duration_s']:.0f} s of the arm's clock", ""]
    lines.append(f"{'length':8s}{'true':>10s}{'twin before':>13s}{'twin after':>12s}{'online':>10s}{'± std':>9s}"
                 f"{'batch':>10s}{'± std':>9s}")
    for k in names:
        true = r["true_end"][k]
        lines.append(f"{k:8s}{true:10.4f}{r['twin_initial'][k]:13.4f}{r['twin_final'][k]:12.4f}"
                     f"{est.get(k, float('nan')):10.4f}{std.get(k, float('nan')):9.4f}"
                     f"{batch['parameters'][k]:10.4f}{batch['std'][k]:9.4f}")
    if r["drift_m_per_s"]:
        lines.append("true = at the end; drift " + ", ".join(f"{k} {1000 * v * 60:+.2f} mm/min"
                                                           for k, v in r["drift_m_per_s"].items())
                     + f" (forget {r['forget']:g}); the estimate trails it by "
                     + ", ".join(f"{k} {v:.1f} s" for k, v in r["drift_lag_s"].items()))
    lines.append(f"batch: lstsq of the offline demo's campaign ({batch['poses']} poses) on the same simulated arm")
    lines.append("")

    def mm(v):
        return "skipped" if v is None else f"{1000 * v:.1f}"

    lines.append("TCP error at the targets (mm): the wrong twin's plans "
                 + ", ".join(mm(v) for v in r["tcp_error_wrong_twin_m"]) + "; round 1 "
                 + ", ".join(mm(v) for v in r["tcp_error_first_round_m"])
                 + f"; round {r['rounds']} " + ", ".join(mm(v) for v in r["tcp_error_last_round_m"]))
    for s in r["swaps"]:
        lines.append(f"twin {s['version']} in use at t={s['t']:.1f} s: {Path(s['params']).name} "
                     f"(moved {s['moved_sigmas']:.1f} sigmas, {1000 * s['tcp_effect_m']:.1f} mm of TCP)")
    g = r["glitches"]
    lines.append(f"{r['observations']} tracker samples in the estimate, {r['outliers']} rejected by the gate; "
                 f"{g['injected']} glitches injected, {g['rejected_glitches']} of them rejected")
    lines.append("seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in r["seconds"].items()))
    lines.append("files: " + ", ".join(str(v) for v in (*r["files"]["corrected"], r["files"].get("picture", ""),
                                                         r["files"]["report"]) if v))
    return "\n".join(lines)
