"""The paper's sim-to-real correction loop (``armtwin demo``), as a library workflow.

1. A "true" robot stands in for the real arm on the bridge's ``sim`` backend (feedback noise, TCP
   measurement noise). The twin's lengths are wrong by a few centimetres (the family's demo
   defaults, or ``twin_set`` overrides). Its verdicts are provisional until the loop has
   measured: pairs it puts in contact where the arm stands go unchecked (the arm is there), and
   a target it cannot reach freely (out of its reach, reachable only in collision, no path) is
   visited at the nearest point it reaches instead.
2. The twin's transition table is filled on the scene; the planner plans to each target from
   where the arm stands and the final approach is refined with inverse kinematics on the twin's
   model (every segment off the grid proven free, :mod:`armtwin.rl.segment`).
3. The plan runs on the arm through the safety layer; the TCP error at each target is measured:
   the "before" figure.
4. The all-zero pose and D-optimal measurement poses from the planner's lattice are visited
   through the bridge (paths planned on the table, :mod:`armtwin.workflows.travel`; a plan that
   cannot leave the arm's part of the grid goes back the way the arm came) and measured, and
   the arm returns home; the lengths are identified (lstsq with standard errors; the paper's
   per-point figures alongside); the URDF and parameter set are rewritten.
5. The table is refilled for the corrected twin, whose verdicts stand (a target out of its
   reach is the error), the targets are replanned and executed: the "after" figure.
6. A report: lengths (true, initial twin, identified +- std), TCP errors before/after, how many
   states of the executed paths are uncertain (collide in some but not all twins drawn from the
   lengths' uncertainty: before, the initial set's ``[uncertainty]`` or :data:`PRIOR_STD_FRACTION`
   of each length; after, the identified covariance), the explanation table (the paper's Table 1 layout),
   timings; files in the output folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write
from armtwin.urdf import apply_overrides, load_robot
from armtwin.values import fmt_vec

from .progress import Stages

#: how well each length is known before identification when the initial set does not say (its
#: ``[uncertainty]``): this fraction of the length, as read off a drawing (the demo's initial twin
#: is wrong by 5-15 %)
PRIOR_STD_FRACTION = 0.05
#: grid states nearest a target the initial twin cannot reach, each refined towards it by IK
NEAREST_CANDIDATES = 8


class CorrectionLoop:
    """One run of the correction loop; :meth:`run` returns the report (JSON-able dict)."""

    def __init__(self, true_ps, twin_ps, scene, *, bins, targets, tolerance, poses, noise, feedback_noise,
                 planner, seed, out, cache_dir, stages):
        from armtwin.twin import load_scene

        self.true_ps, self.twin_ps = true_ps, twin_ps
        self.scene = load_scene(scene, family=true_ps.family.name)
        self.bins = bins[0] if len(bins) == 1 else tuple(bins)
        self.targets = [np.asarray(t, dtype=float) for t in targets]
        self.tolerance = tolerance
        self.n_poses = poses
        self.noise, self.feedback_noise = noise, feedback_noise
        self.planner = planner
        self.seed = seed
        self.out = out
        self.cache_dir = cache_dir
        self.stages = stages
        self.files: dict[str, str] = {}
        #: targets the initial twin could not reach freely: where its first run went instead
        self.substitutes: list[dict] = []
        self._trail: list[np.ndarray] = []
        #: pairs the initial twin put in contact where the arm stood: unchecked until identified
        self.unchecked: list[str] = []
        self.view = None            # a DemoView, set by the command with --view

    # ------------------------------------------------------------------ building blocks
    def _table(self, twin):
        from armtwin.rl import Grid, build_table

        grid = Grid.for_robot(twin.params, self.bins)
        return build_table(twin, grid, cache_dir=self.cache_dir)

    def _plan_to(self, table, goal_mask, q_from, twin=None):
        """Grid states from the arm's joints ``q_from`` into ``goal_mask``, planned on the table."""
        from armtwin.rl.paths import plan_path
        from armtwin.rl.pickplace import segment_checker

        return plan_path(table, goal_mask, q_from, planner=self.planner,
                         segment_collides=None if twin is None else segment_checker(twin))

    def _travel(self, arm, table, twin, target=None, pose=None):
        """Plan on the table from the arm's joints to TCP ``target`` (then refine it with IK) or
        to the exact joint state ``pose``, and drive the arm there through the safety layer."""
        from .travel import path_to_pose, path_to_target

        q_now = arm.read().q
        trail = self._trail_q()
        if pose is not None:
            path = path_to_pose(table, twin, q_now, pose, planner=self.planner, trail=trail)
        else:
            path, _ = path_to_target(table, twin, q_now, target, self.tolerance, planner=self.planner, trail=trail)
        return self._drive(arm, twin, path)

    def _drive(self, arm, twin, path):
        """Execute ``path`` through the safety layer, come to rest, and add it to the trail."""
        from armtwin.bridge import execute_path

        self._last_path = path
        report = execute_path(arm, path, settle_tol=self._settle(twin))
        arm.backend.sleep(0.1)          # come to rest before anything is measured
        self._trail.append(np.asarray(path, dtype=float))
        return report

    def _trail_q(self):
        """The joint states the arm came along under the current twin, oldest first (None at
        first): a plan that cannot leave the arm's part of the grid goes back along them."""
        return np.vstack(self._trail) if self._trail else None

    @staticmethod
    def _settle(twin):
        from .travel import settle_tolerance

        return settle_tolerance(twin.params, 0.0005)

    def _visit_targets(self, twin, table, arm, sim, provisional=None):
        """Visit every target; the TCP error is measured on the (simulated) real arm.

        ``provisional`` (the initial twin's run): target index -> why the twin cannot reach it
        freely. The twin's lengths are in doubt, so its verdict is too: the arm goes to the
        nearest point the twin reaches freely instead (:meth:`_travel_nearest`), and so does a
        target the twin finds no collision-free path to. After identification (``None``) every
        verdict stands."""
        errors, finals, paths = [], [], []
        self._paths = paths
        for i, target in enumerate(self.targets):
            why = None if provisional is None else provisional.get(i)
            if why is None:
                try:
                    self._travel(arm, table, twin, target=target)
                except ArmtwinError as exc:
                    if provisional is None:
                        raise
                    why = str(exc)
            if why is not None:
                why = why.split("; expected", 1)[0]
                self._travel_nearest(arm, table, twin, i, why)
            measured = sim.measure_tcp()
            errors.append(float(np.linalg.norm(measured - target)))
            finals.append((arm.read().q.copy(), measured))
            paths.append(self._last_path)
        if self.view is not None:
            self.view.show_run(paths, finals, twin.params)
        return errors, finals

    def _travel_nearest(self, arm, table, twin, i: int, why: str) -> None:
        """Drive the arm to the nearest point to target ``i`` that ``twin`` reaches freely from
        where the arm is: the grid states of the arm's component nearest the target, each refined
        towards it by IK on a proven-free segment; the best one. Recorded in ``self.substitutes``."""
        from armtwin.rl.paths import plan_joint_path
        from armtwin.rl.pickplace import REFINE_STEPS, refine_ik, segment_checker

        from .travel import reachable_from

        target = self.targets[i]
        q_now = np.clip(arm.read().q, twin.params.lower, twin.params.upper)
        seg = segment_checker(twin)
        comp = np.flatnonzero(reachable_from(table, twin, q_now) & ~table.collides)
        d = np.linalg.norm(table.tcp[comp].astype(float) - target, axis=1)
        best = None
        for s in comp[np.argsort(d)[:NEAREST_CANDIDATES]]:
            q, refined = refine_ik(twin, table.grid.q(s), target, max_move=REFINE_STEPS * table.grid.step_size)
            dist = float(np.linalg.norm(twin.params.family.fk(q, twin.params.p) - target))
            if best is None or dist < best[0]:
                best = (dist, int(s), q, refined)
        if best is None:
            raise ArmtwinError(f"target {i + 1}: {why}; and no free grid state is connected to the arm's joint "
                               f"state {np.round(q_now, 4).tolist()}")
        dist, s, q, refined = best
        goal = np.zeros(table.n_states, dtype=bool)
        goal[s] = True
        path = plan_joint_path(table, goal, q_now, planner=self.planner, segment_collides=seg, trail=self._trail_q())
        if refined:
            path = np.vstack([path, q[None]])
        self._drive(arm, twin, path)
        aim = twin.tcp(path[-1])
        self.substitutes.append({"target": i + 1, "why": why, "aim": aim.tolist(),
                                 "aim_distance_m": float(np.linalg.norm(aim - target))})
        self.stages.note(f"target {i + 1}: the initial twin's verdict is provisional ({why}); its first run goes to "
                         f"the nearest point that twin reaches freely, {1000 * float(np.linalg.norm(aim - target)):.1f} "
                         "mm from it")

    def _resolution(self, table) -> float:
        free = ~table.collides
        step = np.linalg.norm(table.tcp[table.next_state].astype(float) - table.tcp[:, None, :].astype(float), axis=2)
        return float(step[free].max())

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        from armtwin.bridge import SafeArm, SimBackend
        from armtwin.identify import identify
        from armtwin.identify.rewrite import identified_params, rewrite_urdf, write_params
        from armtwin.urdf import LengthUncertainty
        from armtwin.twin import Twin

        st = self.stages
        fam = self.true_ps.family
        sim = SimBackend(self.true_ps, self.scene, tcp_noise=self.noise, feedback_noise=self.feedback_noise,
                         seed=self.seed, realtime=False)
        sim.connect()
        twin = self._initial_twin(sim)
        try:
            provisional = self._check_targets(sim.twin, twin)
            with st.stage("fill_initial", f"filling the initial twin's transition table ({self._n_states()} states)"):
                table = self._table(twin)
                resolution = self._resolution(table)
                if self.tolerance is None:
                    self.tolerance = 0.5 * resolution
                st.note(f"{int(table.collides.sum())} of {table.n_states} states collide; one bin step moves the "
                        f"TCP at most {1000 * resolution:.1f} mm")
            arm = SafeArm(sim, twin)
            with st.stage("execute_before", f"planning and executing {len(self.targets)} target{'s' if len(self.targets) != 1 else ''} on the arm"):
                before, finals_before = self._visit_targets(twin, table, arm, sim, provisional)
                st.note("TCP error " + ", ".join(f"{1000 * e:.1f}" for e in before) + " mm")
                prior = self.twin_ps.uncertainty
                if prior is None:
                    prior = LengthUncertainty.from_std(fam.param_names, {k: PRIOR_STD_FRACTION * abs(v)
                                                                         for k, v in self.twin_ps.lengths.items()})
                uncertain_before = self._uncertain_on_paths(self.twin_ps.with_uncertainty(prior), self._paths)
            with st.stage("measure", f"choosing {self.n_poses} measurement poses and measuring them"):
                meas_q, meas_tcp = self._measure(arm, twin, table, sim)
            with st.stage("identify", "identifying the lengths and rewriting the URDF"):
                zero_x = float(meas_tcp[0, 0])
                fit = identify(fam, meas_q, meas_tcp, zero_x=zero_x, method="lstsq", nominal=self.twin_ps.lengths)
                fit.robot = self.true_ps.name
                # the paper's per-point method, on the poses where its 3x3 system is well conditioned
                from armtwin.identify.perpoint import SINGULAR_LIMIT, per_point_condition

                good = np.flatnonzero(per_point_condition(fam, meas_q[1:]) < min(SINGULAR_LIMIT, 100.0)) + 1
                paper = identify(fam, meas_q[good], meas_tcp[good], zero_x=zero_x, method="per-point")
                urdf_out, params_out = self.out / "twin-corrected.urdf", self.out / "twin-corrected.toml"
                name = f"{self.true_ps.name}-corrected"
                rewrite_urdf(self.twin_ps.urdf(), fam, fit.parameters, urdf_out, force=True,
                             geometry=self.twin_ps.geometry, name=name)
                write_params(self.twin_ps, fit.parameters, params_out, force=True, name=name, covariance=fit.covariance)
                self.files.update(urdf=str(urdf_out), params=str(params_out))
                corrected = identified_params(self.twin_ps, fit.parameters, name=name, covariance=fit.covariance)
                st.note("identified " + ", ".join(f"{k} = {v:.4f} ± {fit.std.get(k, float('nan')):.4f}"
                                                  for k, v in fit.parameters.items()) + " m")
            png_before = self._render_at_target(twin, finals_before[0])
            twin.close()
            twin = Twin(corrected, self.scene, urdf_path=urdf_out)
            self._trail = []                      # proven for the initial twin only
            self._check_targets(None, twin)       # the corrected twin's verdicts stand
            with st.stage("fill_corrected", "refilling the corrected twin's table"):
                table = self._table(twin)
            arm = SafeArm(sim, twin)
            with st.stage("execute_after", "replanning and executing the targets again"):
                after, finals_after = self._visit_targets(twin, table, arm, sim)
                st.note("TCP error " + ", ".join(f"{1000 * e:.1f}" for e in after) + " mm")
                uncertain_after = self._uncertain_on_paths(corrected, self._paths)
                st.note(f"uncertain path states: {uncertain_before['uncertain']} of {uncertain_before['states']} before "
                        f"identification, {uncertain_after['uncertain']} of {uncertain_after['states']} after")
                explanation = self._explain(corrected, twin, table)
            self._picture(png_before, self._render_at_target(twin, finals_after[0]))
        finally:
            twin.close()
            sim.close()
        self.files["measurements"] = str(self.out / "measurements.csv")
        self.files["picture"] = str(self.out / "before-after.png")
        return {
            "robot": self.true_ps.name,
            "family": fam.name,
            "scene": self.scene.name,
            "grid_bins": table.grid.shape,
            "n_states": int(table.n_states),
            "grid_resolution_m": resolution,
            "tolerance_m": float(self.tolerance),
            "targets": [t.tolist() for t in self.targets],
            "true": dict(self.true_ps.lengths),
            "twin_initial": dict(self.twin_ps.lengths),
            "identified": dict(fit.parameters),
            "std": dict(fit.std),
            "identification": fit.to_json(),
            "per_point_mean": {k: float(np.mean([d[k] for d in paper.per_point])) for k in fam.param_names},
            "per_point_poses": len(paper.per_point),
            "tcp_error_before_m": before,
            "substitutes_before": list(self.substitutes),
            "unchecked_before": list(self.unchecked),
            "tcp_error_after_m": after,
            "measurement_noise_m": self.noise,
            "uncertain_path_states": {"before": uncertain_before, "after": uncertain_after},
            "explanation": explanation,
            "seconds": {k: round(v, 3) for k, v in self.stages.seconds.items()},
            "files": dict(self.files),
        }

    def _uncertain_on_paths(self, ps, paths) -> dict:
        from .risk import uncertain_path_states

        return uncertain_path_states(ps, self.scene, paths, seed=self.seed)

    def _initial_twin(self, sim):
        """The initial twin, with the pairs it puts in contact where the arm stands unchecked.

        The arm is really there, so a contact the twin reports at that joint state is the wrong
        lengths' doing (a shoulder too low sinks a link into the base): its verdicts are
        provisional until the loop has measured, as the twin's other verdicts are. Recorded in
        ``self.unchecked``; the corrected twin checks every pair again."""
        from armtwin.twin import Twin

        twin = Twin(self.twin_ps, self.scene)
        q0 = np.clip(sim.read().q, self.twin_ps.lower, self.twin_ps.upper)
        pairs = twin.contacts(q0)
        if not pairs:
            return twin
        twin.close()
        twin = Twin(self.twin_ps, self.scene, unchecked=pairs)
        self.unchecked = ["-".join(p) for p in sorted(twin.unchecked_pairs)]
        self.stages.note(f"the initial twin puts the arm where it stands, {np.round(q0, 4).tolist()}, in contact "
                         f"({', '.join(self.unchecked)}); the real arm is there, so these pairs go unchecked until "
                         "the loop has measured")
        return twin

    def _check_targets(self, true_twin, twin) -> dict[int, str]:
        """Every target clear of the obstacles and within reach of the true arm (``true_twin``,
        when given) and of ``twin``. The initial twin's lengths are wrong, so its "out of reach"
        and "reachable only in collision" are provisional: returned (target index -> why) for the
        first run to go as near as that twin can; after identification they are errors."""
        from armtwin.rl.targets import check_target, target_reach

        provisional: dict[int, str] = {}
        for i, target in enumerate(self.targets):
            what = f"target {i + 1}"
            if true_twin is not None:
                check_target(true_twin, target, what)
            found = target_reach(twin, target, what)
            if found.q is not None:
                continue
            if true_twin is None or found.problem == "obstacle":
                raise ArmtwinError(found.message)
            provisional[i] = found.message
        return provisional

    def _n_states(self) -> int:
        b = np.broadcast_to(np.asarray(self.bins), (3,))
        return int(np.prod(b))

    def _measure(self, arm, twin, table, sim):
        """Visit the zero pose and D-optimal poses from the lattice; append them to measurements.csv."""
        from armtwin.bridge import measure
        from armtwin.bridge.measuring import sim_tcp_source
        from armtwin.identify import suggest_poses

        fam = self.twin_ps.family
        from .travel import reachable_from

        path = self.out / "measurements.csv"
        if path.exists():
            path.unlink()
        source = sim_tcp_source(sim)
        # the all-zero pose exactly first (its TCP_x is the identification's zero-x) ...
        zero = np.zeros((1, 3))
        self._travel(arm, table, twin, pose=zero[0])
        measure(arm, zero, path, tcp_source=source, settle_tol=self._settle(twin))
        # ... then D-optimal picks among the states connected to it, every move out of which is free
        calm = ~table.failure_mask().any(axis=1)
        reach = reachable_from(table, twin, arm.read().q, among=calm, at_least=4 * self.n_poses)
        free = np.flatnonzero(reach & calm)
        if len(free) < 4 * self.n_poses:         # a grid cut up near the obstacles: any free state joined
            free = np.flatnonzero(reach & ~table.collides)
        rng = np.random.default_rng(self.seed)
        cand_s = rng.choice(free, size=min(len(free), 4000), replace=False)
        picked = suggest_poses(fam, self.twin_ps.p, table.grid.q(cand_s), self.n_poses)
        poses = np.vstack([zero, table.grid.q(cand_s[picked])])
        for i in range(1, len(poses)):
            self._travel(arm, table, twin, pose=poses[i])
            # measure() continues an existing file: rows 0..i-1 are done, so it measures pose i
            measure(arm, poses[: i + 1], path, tcp_source=source, settle_tol=self._settle(twin))
        # back home before the twin is replaced: a pose the wrong twin found free near an obstacle
        # may be in contact on the real arm, where the corrected twin could not plan out of it
        self._travel(arm, table, twin, pose=self.twin_ps.home)
        from armtwin.identify import read_measurements

        m = read_measurements(path, fam)
        return m.q, m.tcp

    def _explain(self, ps, twin, table, n: int = 10):
        """The paper's Table 1: derive the lengths from ``n`` joint states and TCPs sampled while the
        learned policy runs in the corrected twin (from home to each target, then target to target)."""
        from armtwin.identify import explain
        from armtwin.identify.perpoint import SINGULAR_LIMIT, per_point_condition
        from armtwin.rl import goal_states

        home = ps.home
        samples, q_from = [], home
        for target in self.targets:
            path = self._plan_to(table, goal_states(table, target, self.tolerance), q_from)
            samples.extend(path.tolist())
            q_from = table.grid.q(path[-1])
        states = np.unique(samples)
        q = table.grid.q(states)
        q = q[per_point_condition(ps.family, q) < SINGULAR_LIMIT]
        rng = np.random.default_rng(self.seed)
        q = q[rng.choice(len(q), size=min(n, len(q)), replace=False)]
        _, tcp = twin.check_batch(q)
        return explain(ps, q, tcp, zero_x=float(twin.tcp(home)[0])).to_json()

    def _render_at_target(self, twin, final) -> np.ndarray:
        """The twin at the arm's final joints for target 1: target green, measured TCP red."""
        q, measured = final
        points = [(self.targets[0], 0.012, (0.1, 0.8, 0.2)), (measured, 0.008, (0.9, 0.1, 0.1))]
        return twin.render(np.clip(q, twin.params.lower, twin.params.upper), width=480, height=360,
                           highlight=False, points=points)

    def _picture(self, before: np.ndarray, after: np.ndarray) -> None:
        from PIL import Image, ImageDraw

        from armtwin.io import save_png

        img = Image.fromarray(np.hstack([before, after]))
        draw = ImageDraw.Draw(img)
        draw.text((10, 10), "before: initial twin (green target, red = real TCP)", fill=(0, 0, 0))
        draw.text((before.shape[1] + 10, 10), "after: corrected twin", fill=(0, 0, 0))
        save_png(np.asarray(img), self.out / "before-after.png")


def demo_setup(robot, *, true_set=(), twin_set=(), targets=None, n_targets: int = 4, bins=None):
    """The demo's inputs from a robot and the user's choices: ``(true_ps, twin_ps, targets, bins)``.

    ``twin_set``: overrides that make the initial twin wrong (default: the family's demo
    deviation); ``targets``: points (m) or None for the family's first ``n_targets``.
    """
    true_ps = load_robot(robot, overrides=list(true_set))
    fam = true_ps.family.name
    demo = true_ps.family.demo
    if demo is None and not (twin_set and targets and bins):
        raise ArmtwinError(f"the {fam} family has no demo defaults; give --twin-set, --target and --bins")
    if twin_set or demo is None:
        twin_ps = apply_overrides(true_ps, list(twin_set) + [f"name={true_ps.name}-twin"])
    else:
        twin_ps = true_ps.with_lengths({k: true_ps.lengths[k] + d for k, d in demo.deviation.items()},
                                       name=f"{true_ps.name}-twin")
    if np.allclose(twin_ps.p, true_ps.p):
        raise ArmtwinError("--twin-set leaves the twin equal to the true robot; expected at least one length to differ")
    bins = tuple(bins) if bins else (demo.bins if demo is not None else (31, 31, 31))
    if len(bins) not in (1, 3):
        raise ArmtwinError(f"--bins takes one value or three; got {len(bins)}")
    for j, b in enumerate(bins):
        if int(b) < 2:
            raise ArmtwinError(f"bins must be >= 2 per joint; got {b} for joint {j + 1}")
    if targets:
        chosen = [tuple(float(v) for v in t) for t in targets]
    else:
        defaults = list(demo.targets) if demo is not None else []
        if n_targets > len(defaults):
            raise ArmtwinError(f"--targets {n_targets}: there are {len(defaults)} default targets for "
                               f"the {fam} family; expected at most that, or give your own with --target X Y Z")
        chosen = defaults[:n_targets]
    return true_ps, twin_ps, chosen, bins


def random_twin_set(true_ps, rng, low: float, high: float) -> list[str]:
    """``--twin-set`` overrides that make every length of ``true_ps`` wrong by ``low``..``high``
    metres (uniform, random sign), within the plausible range of a length read off a drawing:
    the same sign and half to twice the true magnitude (the other sign is taken when one leaves
    it). For sweeps of the loop over twin errors (``rng``: a seeded numpy Generator)."""
    if not 0 < low <= high:
        raise ArmtwinError(f"twin errors must satisfy 0 < low <= high; got {low}, {high}")
    out = []
    for name, true in true_ps.lengths.items():
        for _ in range(100):
            d = float(rng.uniform(low, high)) * (1.0 if rng.random() < 0.5 else -1.0)
            for value in (true + d, true - d):
                if np.sign(value) == np.sign(true) and 0.5 * abs(true) <= abs(value) <= 2.0 * abs(true):
                    break
            else:
                continue
            out.append(f"{name}={value:.4f}")
            break
        else:
            raise ArmtwinError(f"no error of {low}..{high} m keeps {name} = {true} m plausible")
    return out


def run_demo(true_ps, twin_ps, scene, targets, bins, *, out, stages=None, view=None, **options) -> dict:
    """Run the correction loop; writes its files and ``report.json`` into ``out`` and returns the
    report. ``options`` go to :class:`CorrectionLoop` (tolerance, poses, noise, feedback_noise,
    planner, seed, cache_dir)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArmtwinError(f"cannot create output folder {out}: {exc}") from None
    loop = CorrectionLoop(true_ps, twin_ps, scene, bins=bins, targets=targets, out=out,
                          stages=stages or Stages(total=6), **options)
    if view is not None:
        loop.view = view(loop)
    report = loop.run()
    report["files"]["report"] = str(out / "report.json")
    atomic_write(out / "report.json", json.dumps(report, indent=2) + "\n")
    return report


def text_report(r: dict) -> str:
    names = list(r["true"])
    lines = [f"armtwin demo: {r['robot']} ({r['family']}), scene {r['scene']}, grid {r['grid_bins']} "
             f"({r['n_states']} states, resolution {1000 * r['grid_resolution_m']:.1f} mm per bin step)", ""]
    lines.append(f"{'length':8s}{'true':>10s}{'twin before':>13s}{'identified':>12s}{'± std':>10s}{'error':>10s}")
    for k in names:
        err = r["identified"][k] - r["true"][k]
        lines.append(f"{k:8s}{r['true'][k]:10.4f}{r['twin_initial'][k]:13.4f}{r['identified'][k]:12.4f}"
                     f"{r['std'].get(k, float('nan')):10.4f}{err:+10.4f}")
    lines.append("")
    lines.append(f"per-point (paper's method, eqs. 5/8), mean over the {r['per_point_poses']} poses where its 3x3 system has condition < 100: "
                 + ", ".join(f"{k} = {v:.4f}" for k, v in r["per_point_mean"].items()))
    lines.append("")
    lines.append(f"{'target':8s}{'x':>8s}{'y':>8s}{'z':>8s}{'TCP error before':>19s}{'after':>10s}")
    for i, (t, b, a) in enumerate(zip(r["targets"], r["tcp_error_before_m"], r["tcp_error_after_m"])):
        lines.append(f"{i + 1:<8d}{t[0]:8.3f}{t[1]:8.3f}{t[2]:8.3f}{1000 * b:16.1f} mm{1000 * a:7.1f} mm")
    if r.get("unchecked_before"):
        lines.append(f"the initial twin put the arm in contact where it stood ({', '.join(r['unchecked_before'])}): "
                     "those pairs went unchecked until the lengths were identified")
    for sub in r.get("substitutes_before", []):
        lines.append(f"target {sub['target']}: the initial twin could not reach it freely ({sub['why']}); its first "
                     f"run went to the nearest point that twin reaches, {fmt_vec(sub['aim'])} m, "
                     f"{1000 * sub['aim_distance_m']:.1f} mm from it")
    before, after = np.array(r["tcp_error_before_m"]), np.array(r["tcp_error_after_m"])
    lines.append(f"worst error {1000 * before.max():.1f} mm -> {1000 * after.max():.1f} mm "
                 f"({before.max() / max(after.max(), 1e-12):.0f}x smaller)")
    lines.append("")
    ex = r["explanation"]
    lines.append(f"explanation (paper's Table 1 layout): parameters derived from {ex['n_samples']} joint states "
                 "and TCP positions sampled while the learned policy runs in the corrected twin")
    lines.append(f"{'':16s}" + "".join(f"{k:>12s}" for k in names))
    lines.append(f"{'Robot len. [m]':16s}" + "".join(f"{ex['lengths'][k]:12.4f}" for k in names))
    lines.append(f"{'Avg. dev. [m]':16s}" + "".join(f"{ex['avg_dev_m'][k]:12.2e}" for k in names))
    lines.append(f"{'Avg. dev. [%]':16s}" + "".join(f"{ex['avg_dev_pct'][k]:12.2e}" for k in names))
    lines.append("")
    u = r.get("uncertain_path_states")
    if u:
        b, a = u["before"], u["after"]
        spread = lambda d: max(d["std_m"].values(), default=0.0) * 1000   # noqa: E731
        lines.append(f"uncertain path states (collide in some of {b['samples']} twins drawn from the lengths' "
                     f"uncertainty): {b['uncertain']} of {b['states']} before identification (± {spread(b):.1f} mm), "
                     f"{a['uncertain']} of {a['states']} after (± {spread(a):.1f} mm)")
        lines.append("")
    lines.append("seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in r["seconds"].items()))
    lines.append("files: " + ", ".join(r["files"].values()))
    return "\n".join(lines)
