"""Planning any arm to any reachable point where no table fits: ``train`` on the lattice, and the
path files it writes followed by ``run``, ``execute`` and the view.

:func:`choose_planner` keeps the paper's table where ``bins**n`` states fit and names the
lattice search (:mod:`armtwin.rl.lattice_plan`) and why where they do not. :func:`train_lattice`
plans from a start (default the robot's home) to the goal's free IK branches and writes the path
file (:mod:`armtwin.rl.path_io`). :func:`join_path` brings an arm from where it stands onto a
stored path (a straight segment proven free, else a lattice search to the nearest waypoint it
can reach) and :func:`verify_path` proves every segment of a path again in a twin, as the
safety layer would refuse it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armtwin.errors import ArmtwinError

if TYPE_CHECKING:
    from armtwin.rl.lattice_plan import LatticePlan


def choose_planner(ps, bins, planner: str | None) -> tuple[str, str]:
    """``("table" | "lattice", why)``: ``planner`` as asked (``"lattice"``, or a table planner),
    else the table where its states fit and the lattice where they do not. A table planner asked
    for a grid that does not fit is the table builder's error."""
    from armtwin.rl.lattice_plan import grid_states, table_fits

    n, shape = grid_states(ps, bins)
    fits, why = table_fits(n)
    size = f"{' x '.join(map(str, shape))} = {n:,} states"
    if planner == "lattice":
        return "lattice", f"--planner lattice asked for it (a table of {size} {'would fit' if fits else 'does not fit'})"
    if fits:
        return "table", f"a table of {size} fits"
    if planner is not None:
        raise ArmtwinError(f"a table of {size}: {why}; expected fewer bins, or --planner lattice (the lattice search "
                           "needs no table)")
    return "lattice", f"a table of {size} does not fit: {why.removeprefix(f'{n:,} grid states ')}"


@dataclass
class LatticeTraining:
    """What :func:`train_lattice` did: the plan, the start, the why, and seconds spent."""

    plan: "LatticePlan"
    start: np.ndarray
    reason: str
    seconds: float
    summary: dict


def train_lattice(ps, scene, goal, bins, *, output: str, start=None, tolerance: float | None = None,
                  epsilon: float | None = None, max_expansions: int | None = None, timeout: float | None = None,
                  reason: str = "", progress=None) -> LatticeTraining:
    """Plan ``ps`` in ``scene`` from ``start`` (default home) to TCP ``goal`` on the lattice of
    ``bins`` per joint over its joint limits, then write the path file ``output``. The goal is
    checked first (obstacle, reach, free IK branch: :func:`armtwin.rl.targets.check_target`)."""
    from armtwin.rl.approach import exact_goal
    from armtwin.rl.lattice import DEFAULT_EPSILON, DEFAULT_MAX_EXPANSIONS, Lattice
    from armtwin.rl.lattice_plan import grid_states, plan_to_target
    from armtwin.rl.path_io import save_path_file
    from armtwin.rl.targets import check_target
    from armtwin.twin import Twin

    _, shape = grid_states(ps, bins)
    lattice = Lattice(ps.lower, ps.upper, shape)
    q0 = np.asarray(ps.home if start is None else ps.check_q(start, "--start"), dtype=float)
    t0 = time.perf_counter()
    with Twin(ps, scene) as twin:
        if twin.in_collision(q0):
            raise ArmtwinError(f"start {np.round(q0, 4).tolist()} collides in the twin ({twin.contacts(q0)}); "
                               "expected a free joint state")
        reach_q = check_target(twin, goal, "goal")
        found = exact_goal(twin, goal, extra=reach_q)
        try:
            plan = plan_to_target(twin, lattice, q0, goal, goal=found,
                                  epsilon=DEFAULT_EPSILON if epsilon is None else epsilon,
                                  max_expansions=DEFAULT_MAX_EXPANSIONS if max_expansions is None else max_expansions,
                                  timeout=timeout, progress=progress)
        except ArmtwinError as exc:          # name the options that move the limits
            raise ArmtwinError(str(exc).replace("(raise the limit, or a larger epsilon)",
                                                "(raise --max-expansions or --timeout, or a larger --epsilon)")) from None
    tol = _tolerance(ps) if tolerance is None else float(tolerance)
    summary = plan.summary()
    save_path_file(output, ps=ps, scene=scene, lattice=lattice, goal=goal, start=q0, path_q=plan.path_q,
                   states=plan.search.states, tolerance=tol, reason=reason, search=summary)
    return LatticeTraining(plan, q0, reason, time.perf_counter() - t0, summary)


def _tolerance(ps) -> float:
    tol = getattr(ps, "task_tolerance", None)
    if tol is None:
        fam = getattr(ps, "family", None)
        tol = None if fam is None else fam.task_tolerance
    return 0.01 if tol is None else float(tol)


def verify_path(twin, path_q) -> tuple[bool, str]:
    """``(free, why)``: every straight segment of ``path_q`` (and every waypoint) proven free in
    ``twin`` by its clearance; ``why`` names the first that is not."""
    from armtwin.rl.pickplace import segment_checker

    seg = segment_checker(twin)
    P = np.asarray(path_q, dtype=float)
    for i in range(len(P)):
        b = P[min(i + 1, len(P) - 1)]
        if seg(P[i], b):
            return False, f"segment {i + 1} (from {np.round(P[i], 4).tolist()}): {seg.explain(P[i], b)}"
    return True, ""


def join_path(twin, q_from, path_q, lattice, *, max_expansions: int | None = None,
              timeout: float | None = None) -> tuple[np.ndarray, int]:
    """``(joint path, lead)``: the way from ``q_from`` onto ``path_q`` (N, n) and along it. The
    first ``lead`` rows come before the path's part that is followed: none when ``q_from`` is its
    start, a straight segment proven free to its start when there is one, else a lattice search
    (checked by the twin) to the nearest waypoint that can be reached, the path followed from there."""
    from armtwin.rl.lattice import DEFAULT_MAX_EXPANSIONS, JointGoals, plan_lattice, shortcut
    from armtwin.rl.lattice_plan import GOAL_SNAP, twin_checks

    P = np.asarray(path_q, dtype=float)
    q = np.clip(np.asarray(q_from, dtype=float), lattice.lower, lattice.upper)
    if np.abs(q - P[0]).max() <= 1e-9:
        return P, 0
    checks = twin_checks(twin)
    if checks.move(("q",) + tuple(q), ("q",) + tuple(P[0]), q, P[0]) and checks.state(("q",) + tuple(q), q):
        return np.vstack([q, P]), 1
    found = plan_lattice(lattice, q, JointGoals(P, snap=GOAL_SNAP), checks=checks,
                         max_expansions=DEFAULT_MAX_EXPANSIONS if max_expansions is None else max_expansions,
                         timeout=timeout)
    lead = shortcut(found.q, lambda a, b: checks.move(("q",) + tuple(a), ("q",) + tuple(b), a, b))
    return np.vstack([lead[:-1], P[found.goal:]]), len(lead) - 1


def path_poses(pf, *, spacing: float = 0.05) -> np.ndarray:
    """The joint states along a path file's path, in order (its segments sampled at most
    ``spacing`` rad, or m, apart per joint)."""
    P = np.asarray(pf.path_q, dtype=float)
    rows = [P[:1]]
    for a, b in zip(P[:-1], P[1:]):
        k = max(1, int(np.ceil(np.abs(b - a).max() / spacing)))
        rows.append(a + np.linspace(0.0, 1.0, k + 1)[1:, None] * (b - a))
    return np.vstack(rows)


def sample_path_poses(pf, n_samples: int, *, seed: int = 0) -> np.ndarray:
    """``n_samples`` joint states (seeded) among :func:`path_poses` and the lattice states the
    search went through: what ``explain`` derives the lengths from."""
    P = path_poses(pf)
    grid = np.array([pf.lattice.q(int(s)) for s in pf.states]).reshape(-1, P.shape[1])
    Q = np.unique(np.vstack([P, grid]), axis=0)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(Q), size=min(int(n_samples), len(Q)), replace=False)
    return Q[np.sort(pick)]


def path_view_planner(path: str, ps, scene):
    """A path file as the live view's planner (:func:`armtwin.cli.view.policy_planner`'s contract):
    ``(planner, goal, tolerance, scene)``; ``planner(q) -> (path_q, path_tcp, None)`` joins the
    stored path from ``q`` (:func:`join_path`) in a twin of its own."""
    from armtwin.rl.path_io import load_path_file
    from armtwin.twin import Twin

    pf = load_path_file(path)
    if ps is not None and ps.urdf_hash() != pf.ps.urdf_hash():
        raise ArmtwinError(f"path file {path} was planned for robot {pf.ps.name!r}; expected one for {ps.name!r}")
    if scene is None:
        scene = pf.scene()
    elif scene.hash() != pf.scene_hash:
        raise ArmtwinError(f"path file {path} was planned in another scene than {scene.name!r}; expected the scene it "
                           "was planned in (leave out --scene to use it)")
    twin = Twin(pf.ps, scene)

    def planner(q):
        joined, _ = join_path(twin, np.asarray(q, dtype=float), pf.path_q, pf.lattice)
        return joined[1:], np.asarray(pf.ps.tcp(joined[1:]), dtype=float), None

    planner.twin = twin          # type: ignore[attr-defined]  (kept open as long as the planner lives)
    return planner, np.asarray(pf.goal, dtype=float), pf.tolerance, scene
