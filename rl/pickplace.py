"""The paper's pick-and-place task, planned in the twin as a sequence of legs.

1. **pre-grasp**: plan on the grid from home to exactly the top of a free vertical approach
   line ``approach`` metres above the pick point (shortened to a half or a quarter when no
   branch has room for it) — every IK branch of the point is tried, each judged on its own
   (:mod:`armtwin.rl.pick_approach`);
2. **approach**: straight down onto the pick point along that branch's line (IK points at most
   5 mm apart, every segment proven free in the twin);
3. **grip** (close the gripper: a held sphere at the TCP from now on), 4. **lift** back up the
   same line, proven free with the object held;
5. **pre-place**: plan with the held object's table to the top of a free line above the place
   point; 6. **lower** onto the place point, 7. **release** (open), 8. **retreat** up, 9. **home**.

The grasp and the release are IK solutions at the points (TCP error within 0.5 mm), not grid
states near them. A point no branch approaches freely is an error naming the point and the free
room above it, never a silent "close enough". :func:`plan_pick_place` returns the
:class:`TaskPlan` (its legs drive a real arm in :mod:`armtwin.workflows.pick_place`);
:func:`pick_and_place` runs it in the twin and reports every stop. :func:`refine_ik` is the
original system's "inaccuracy compensation" (scipy least squares on the family's model), kept
for callers that refine a grid state onto a target.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec, vec3

from .grid import Grid

if TYPE_CHECKING:
    from armtwin.twin import Twin

DEFAULT_BINS = 24
#: m: how far above the pick and place points the approach starts (shortened when out of reach)
APPROACH_M = 0.04
#: m: the straight approach is followed by IK points at most this far apart
LINE_STEP_M = 0.005
#: grid steps per joint an IK refinement may move from the grid state it starts at: the entry
#: search (:data:`armtwin.rl.paths.ENTRY_RADIUS`) finds that state again from the refined pose,
#: so a refinement never strands the arm in a part of the grid it cannot plan out of
REFINE_STEPS = 2.5


def refine_ik(twin: "Twin", q0: ArrayLike, target: ArrayLike, max_move: ArrayLike | None = None) -> tuple[np.ndarray, bool]:
    """Joint state near ``q0`` whose model TCP is closest to ``target`` (the final "inaccuracy
    compensation" approach): within limits — and within ``max_move`` (per joint) of ``q0`` when
    given, so the arm stays where the grid state it came from can be joined again — with the
    straight joint-space segment from ``q0`` proven free in the twin. Returns ``(q, True)``, or
    ``(q0, False)`` when the refinement would collide."""
    q0 = np.clip(np.asarray(q0, float), twin.params.lower, twin.params.upper)
    q = _ik(twin.params, q0, target, max_move)
    if segment_checker(twin)(q0, q):
        return q0, False
    return q, True


def _ik(ps, q0, target, max_move=None):
    from scipy.optimize import least_squares

    lo, hi = ps.lower, ps.upper
    if max_move is not None:
        move = np.broadcast_to(np.asarray(max_move, dtype=float), lo.shape)
        lo, hi = np.maximum(lo, np.asarray(q0, float) - move), np.minimum(hi, np.asarray(q0, float) + move)
    x0 = np.clip(np.asarray(q0, float), lo + 1e-9, hi - 1e-9)
    res = least_squares(lambda q: ps.tcp(q) - target, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
    return np.clip(res.x, lo, hi)


def segment_checker(twin: "Twin") -> "TwinSegments":
    """``segment_collides(q_a, q_b)``: whether the straight joint-space segment is NOT proven free
    in ``twin`` (:mod:`armtwin.rl.segment`: the twin's clearance at samples, refined by
    bisection, against a bound on how fast any arm point moves); its ``explain(q_a, q_b)`` names
    what blocks a segment."""
    return TwinSegments(twin)


class TwinSegments:
    """:class:`~armtwin.rl.segment.SegmentChecker` on a twin: its clearance (PyBullet, every pair
    the twin checks, the held object included) and the rates of its arm model; rebuilt when the
    twin takes or drops a held object."""

    def __init__(self, twin: "Twin"):
        self.twin = twin
        self._key: tuple | None = None
        self._checker = None

    def checker(self) -> Any:
        from armtwin.twin.clearance import Clearance
        from armtwin.twin.geometry import ArmModel

        from .segment import SegmentChecker, motion_rates

        key = (self.twin.held_radius, self.twin.held_id)
        if self._checker is None or key != self._key:
            from .table import fast_fill_applies

            if fast_fill_applies(self.twin):
                rates = motion_rates(ArmModel(self.twin), self.twin.params.lower, self.twin.params.upper)
                self._checker = SegmentChecker(Clearance(self.twin), rates, contacts=self.twin.contacts)
            else:       # any arm: the reference fill's bound on how far a unit of each joint moves any point
                from .fill_reference import displacement_bounds

                rates = displacement_bounds(self.twin.model, np.ones(self.twin.model.nq), self.twin.held_radius)
                self._checker = SegmentChecker(self.twin.clearance_batch, rates, contacts=self.twin.contacts)
            self._key = key
        return self._checker

    def __call__(self, q_a, q_b) -> bool:
        return self.checker()(q_a, q_b)

    def blocking(self, q_a: ArrayLike, q_b: ArrayLike) -> tuple[str, np.ndarray] | None:
        return self.checker().blocking(q_a, q_b)

    def explain(self, q_a: ArrayLike, q_b: ArrayLike) -> str:
        return self.checker().explain(q_a, q_b)


@dataclass
class Leg:
    """One leg of the task: a joint ``path_q`` (N, 3) to follow (empty for a gripper action),
    or a gripper ``action`` (``"close"``/``"open"``); ``held``: the object is in the gripper;
    ``target``: the TCP point the leg ends on."""

    name: str
    path_q: np.ndarray
    action: str | None = None
    held: bool = False
    target: np.ndarray | None = None
    refined: bool = True


@dataclass
class TaskPlan:
    """A planned pick-and-place: its legs, the points and the held object's radius."""

    legs: list[Leg]
    pick: np.ndarray
    place: np.ndarray
    home: np.ndarray
    held_radius: float
    approach: tuple[float, float] = field(default=(APPROACH_M, APPROACH_M))
    #: m: the radius of the regions around the pre-grasp and pre-place points
    tolerance: float = 0.03

    def path_q(self) -> np.ndarray:
        """Every joint state of the motion legs, in order (N, 3)."""
        return np.vstack([leg.path_q for leg in self.legs if leg.action is None])

    def held_mask(self) -> np.ndarray:
        """(N,) bool over :meth:`path_q`: the object is held at that point."""
        return np.concatenate([np.full(len(leg.path_q), leg.held) for leg in self.legs if leg.action is None])

    def gripper_events(self) -> list[tuple[int, str]]:
        """``(index into path_q, action)``: the gripper acts once the arm has reached that point."""
        out, n = [], 0
        for leg in self.legs:
            if leg.action is None:
                n += len(leg.path_q)
            else:
                out.append((n - 1, leg.action))
        return out


def _line(twin: "Twin", q_start: ArrayLike, p_from: np.ndarray, p_to: np.ndarray, what: str) -> np.ndarray:
    """IK joint states (N, nq) moving the TCP straight from ``p_from`` (at ``q_start``) to ``p_to``,
    every segment checked in the twin; the error names ``what`` when the IK or the twin refuses."""
    ps = twin.params
    n = max(1, int(np.ceil(np.linalg.norm(p_to - p_from) / LINE_STEP_M)))
    seg = segment_checker(twin)
    out, q = [np.asarray(q_start, float)], np.asarray(q_start, float)
    for k in range(1, n + 1):
        p = p_from + (p_to - p_from) * k / n
        q_new = _ik(ps, q, p)
        err = float(np.linalg.norm(ps.tcp(q_new) - p))
        if err > 1e-4:
            raise ArmtwinError(f"the {what} is refused: the arm cannot follow the straight line through "
                               f"{fmt_vec(p)} m (IK misses it by {1000 * err:.1f} mm)")
        if seg(q, q_new):
            pairs = twin.contacts(q_new) or [("arm", "obstacle")]
            raise ArmtwinError(f"the {what} is refused: the straight line through {fmt_vec(p)} m collides in the "
                               f"twin ({', '.join('-'.join(p) for p in pairs)})")
        out.append(q_new)
        q = q_new
    return np.asarray(out)


def line_path(twin: "Twin", q_start: ArrayLike, target: ArrayLike, what: str) -> np.ndarray:
    """IK joint states (N, nq) moving the TCP straight from where ``twin`` puts it at ``q_start``
    to ``target``, every segment checked in the twin (a task's approach or lift planned again
    from where the arm stands)."""
    q0 = np.asarray(q_start, dtype=float)
    return _line(twin, q0, twin.tcp(q0), vec3(target, what), what)


def plan_pick_place(twin: "Twin", pick: ArrayLike, place: ArrayLike, *, home: ArrayLike | None = None,
                    bins: "int | tuple[int, ...] | Grid" = DEFAULT_BINS, tolerance: float | None = None,
                    held_radius: float | None = None, approach: float = APPROACH_M, cache_dir: Any = None,
                    planner: str = "shortest", max_steps: int | None = 10_000, legs: Any = None) -> TaskPlan:
    """Plan the task on ``twin`` (see the module docstring); raises ArmtwinError naming the point
    or leg that cannot be done. ``tolerance`` and ``held_radius`` (m) default to the robot
    family's task defaults (``Family.task_tolerance``, ``Family.task_held_radius``).

    Every IK branch's vertical approach onto each point is tried
    (:func:`armtwin.rl.pick_approach.approach_options`), and the legs between them are planned to
    the exact top of each line: ``legs(segments)`` makes the
    :class:`~armtwin.rl.pick_approach.LegPlanner` from the task's
    :class:`~armtwin.rl.pick_approach.HeldSegments` (default: the twin's tables of ``bins``; the
    lattice: :func:`armtwin.rl.lattice_plan.lattice_legs`); the first combination of a pick and a
    place line whose three legs (home to the pick, the carry, back home) all plan wins."""
    from .pick_approach import HeldSegments, TableLegs, approach_options
    from .table import build_table
    from .targets import check_task_points

    ps = twin.params
    tolerance = ps.task_tolerance if tolerance is None else float(tolerance)
    held_radius = ps.task_held_radius if held_radius is None else float(held_radius)
    pick, place = vec3(pick, "pick point"), vec3(place, "place point")
    home = ps.home if home is None else ps.check_q(home, what="home")
    if not approach > 0:
        raise ArmtwinError(f"approach height must be > 0 m; got {approach}")
    twin.set_held(None)
    if twin.in_collision(home):
        raise ArmtwinError(f"home {np.round(home, 4).tolist()} collides; expected a free joint state")
    check_task_points(twin, pick, place, held_radius)
    segments = HeldSegments(twin, held_radius)
    try:
        picks = approach_options(twin, segments, pick, approach, down_held=False, up_held=True, what="pick point")
        places = approach_options(twin, segments, place, approach, down_held=True, up_held=False, what="place point")
        if legs is None:
            grid = bins if isinstance(bins, Grid) else Grid.for_robot(ps, bins)
            twin.set_held(None)
            free_table = build_table(twin, grid, cache_dir=cache_dir)
            twin.set_held(held_radius)
            held_table = build_table(twin, grid, cache_dir=cache_dir)
            planners = TableLegs(segments, free_table, held_table, planner=planner, max_steps=max_steps)
        else:
            planners = legs(segments)
        chosen = _choose_lines(planners, home, picks, places)
    finally:
        twin.set_held(None)
    (pick_line, to_pick), (place_line, carry, back) = chosen
    out: list[Leg] = []
    for line, path, holding in ((pick_line, to_pick, False), (place_line, carry, True)):
        point = place if holding else pick
        out.append(Leg("pre-place" if holding else "pre-grasp", path, held=holding, target=ps.tcp(line.top)))
        out.append(Leg("lower" if holding else "approach", line.q, held=holding, target=point))
        out.append(Leg("release" if holding else "grip", np.zeros((0, len(home))), action="open" if holding else "close",
                       held=holding, target=point))
        out.append(Leg("retreat" if holding else "lift", line.q[::-1].copy(), held=not holding, target=ps.tcp(line.top)))
    out.append(Leg("home", back, target=ps.tcp(home)))
    return TaskPlan(out, pick, place, np.asarray(home, float), float(held_radius), (pick_line.height, place_line.height),
                    tolerance)


def _choose_lines(legs, home, picks, places):
    """The first pick line whose leg from home plans and, with it, the first place line whose carry
    from the pick line's top and whose way back home both plan (place lines nearest the pick
    line's top first): ``((pick line, home -> its top), (place line, carry, back home))``. The
    first planning error when no combination plans."""
    first: ArmtwinError | None = None
    failed: dict[tuple, ArmtwinError] = {}

    def leg(q_from, q_to, held, what):
        key = (tuple(q_from), tuple(q_to), held)
        if key in failed:
            raise failed[key]
        try:
            return legs.to_pose(q_from, q_to, held)
        except ArmtwinError as exc:
            failed[key] = ArmtwinError(f"{what}: {exc}")
            raise failed[key] from None

    backs: dict[int, np.ndarray] = {}
    for pl in picks:
        try:
            to_pick = leg(home, pl.top, False, "the way to the pick point's approach")
        except ArmtwinError as exc:
            first = first or exc
            continue
        for k in sorted(range(len(places)), key=lambda i: float(np.abs(places[i].top - pl.top).sum())):
            pp = places[k]
            try:
                carry = leg(pl.top, pp.top, True, "the carry to the place point's approach")
                if k not in backs:
                    backs[k] = leg(pp.top, home, False, "the way home from the place point")
            except ArmtwinError as exc:
                first = first or exc
                continue
            return (pl, to_pick), (pp, carry, backs[k])
    assert first is not None
    raise first


def pick_and_place(twin: "Twin", pick: ArrayLike, place: ArrayLike, *, home: ArrayLike | None = None,
                   bins: "int | tuple[int, ...] | Grid" = DEFAULT_BINS, tolerance: float | None = None,
                   held_radius: float | None = None, cache_dir: Any = None, max_steps: int | None = 10_000,
                   approach: float = APPROACH_M, planner: str = "shortest") -> Any:
    """Plan and run the task on ``twin``; returns ``(stops, path_q)``.

    ``stops``: dicts with ``name``, ``action``, ``q``, ``tcp``, ``target``, ``tcp_error`` (m),
    ``steps`` (path points of the leg) and ``refined``, one per leg; ``path_q`` (N, 3): every
    joint state visited, for rendering.
    """
    plan = plan_pick_place(twin, pick, place, home=home, bins=bins, tolerance=tolerance, held_radius=held_radius,
                           approach=approach, cache_dir=cache_dir, max_steps=max_steps, planner=planner)
    return task_stops(twin, plan), plan.path_q()


def task_stops(twin: "Twin", plan: TaskPlan) -> list[dict]:
    """One stop per leg of ``plan``: where the twin's TCP ends and how far from the leg's target."""
    stops, q = [], plan.home
    for leg in plan.legs:
        if leg.action is None:
            q = leg.path_q[-1]
        tcp = twin.tcp(q)
        target = leg.target if leg.target is not None else tcp
        stops.append({"name": leg.name, "action": leg.action or "move", "q": np.asarray(q, float), "tcp": tcp,
                      "target": np.asarray(target, float), "tcp_error": float(np.linalg.norm(tcp - target)),
                      "steps": max(len(leg.path_q) - 1, 0), "refined": leg.refined})
    return stops
