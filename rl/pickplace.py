"""The paper's pick-and-place task, planned in the twin as a sequence of legs.

1. **pre-grasp**: plan on the grid from home to the states near a point ``approach`` metres
   above the pick point, then refine onto it with inverse kinematics on the robot's model (the
   original system's "inaccuracy compensation": scipy least squares on ``ps.family.fk`` within
   the joint limits, accepted only if the twin finds it collision-free);
2. **approach**: straight down onto the pick point (IK along the line, every segment checked);
3. **grip** (close the gripper: a held sphere at the TCP from now on), 4. **lift** back up;
5. **pre-place**: plan with the held object's table to above the place point, refine;
6. **lower** onto the place point, 7. **release** (open), 8. **retreat** up, 9. **home**.

An approach that the IK or the twin refuses is an error naming the point, never a silent
"close enough". :func:`plan_pick_place` returns the :class:`TaskPlan` (its legs drive a real
arm in :mod:`armtwin.workflows.pick_place`); :func:`pick_and_place` runs it in the twin and
reports every stop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec, vec3

from .grid import Grid
from .paths import path_to_pose, plan_path
from .transitions import goal_states

DEFAULT_BINS = 24
#: m: how far above the pick and place points the approach starts (shortened when out of reach)
APPROACH_M = 0.04
#: m: the straight approach is followed by IK points at most this far apart
LINE_STEP_M = 0.005
#: grid steps per joint an IK refinement may move from the grid state it starts at: the entry
#: search (:data:`armtwin.rl.paths.ENTRY_RADIUS`) finds that state again from the refined pose,
#: so a refinement never strands the arm in a part of the grid it cannot plan out of
REFINE_STEPS = 2.5


def refine_ik(twin, q0, target, max_move=None):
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
    p = ps.p
    res = least_squares(lambda q: ps.family.fk(q, p) - target, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
    return np.clip(res.x, lo, hi)


def segment_checker(twin) -> "TwinSegments":
    """``segment_collides(q_a, q_b)``: whether the straight joint-space segment is NOT proven free
    in ``twin`` (:mod:`armtwin.rl.segment`: the twin's clearance at samples, refined by
    bisection, against a bound on how fast any arm point moves); its ``explain(q_a, q_b)`` names
    what blocks a segment."""
    return TwinSegments(twin)


class TwinSegments:
    """:class:`~armtwin.rl.segment.SegmentChecker` on a twin: its clearance (PyBullet, every pair
    the twin checks, the held object included) and the rates of its arm model; rebuilt when the
    twin takes or drops a held object."""

    def __init__(self, twin):
        self.twin = twin
        self._key: tuple | None = None
        self._checker = None

    def checker(self):
        from armtwin.twin.clearance import Clearance
        from armtwin.twin.geometry import ArmModel

        from .segment import SegmentChecker, motion_rates

        key = (self.twin.held_radius, self.twin.held_id)
        if self._checker is None or key != self._key:
            rates = motion_rates(ArmModel(self.twin), self.twin.params.lower, self.twin.params.upper)
            self._checker = SegmentChecker(Clearance(self.twin), rates, contacts=self.twin.contacts)
            self._key = key
        return self._checker

    def __call__(self, q_a, q_b) -> bool:
        return self.checker()(q_a, q_b)

    def blocking(self, q_a, q_b):
        return self.checker().blocking(q_a, q_b)

    def explain(self, q_a, q_b) -> str:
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


def _line(twin, q_start, p_from, p_to, what: str) -> np.ndarray:
    """IK joint states (N, 3) moving the TCP straight from ``p_from`` (at ``q_start``) to ``p_to``,
    every segment checked in the twin; the error names ``what`` when the IK or the twin refuses."""
    ps = twin.params
    n = max(1, int(np.ceil(np.linalg.norm(p_to - p_from) / LINE_STEP_M)))
    seg = segment_checker(twin)
    out, q = [np.asarray(q_start, float)], np.asarray(q_start, float)
    for k in range(1, n + 1):
        p = p_from + (p_to - p_from) * k / n
        q_new = _ik(ps, q, p)
        err = float(np.linalg.norm(ps.family.fk(q_new, ps.p) - p))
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


def line_path(twin, q_start, target, what: str) -> np.ndarray:
    """IK joint states (N, 3) moving the TCP straight from where ``twin`` puts it at ``q_start``
    to ``target``, every segment checked in the twin (a task's approach or lift planned again
    from where the arm stands)."""
    q0 = np.asarray(q_start, dtype=float)
    return _line(twin, q0, twin.tcp(q0), vec3(target, what), what)


def _above(twin, point, approach, what) -> tuple[np.ndarray, float]:
    """The point ``approach`` metres above ``point`` (shortened, down to a quarter, while out of
    reach or colliding) and the height used."""
    from .targets import REACH_TOL_M, ik_solutions

    ps = twin.params
    for h in (approach, approach / 2, approach / 4):
        p = point + np.array([0.0, 0.0, h])
        q, err = ik_solutions(ps, p, n_starts=8)
        if err[0] <= REACH_TOL_M and any(not twin.in_collision(qi) for qi in q[err <= REACH_TOL_M]):
            return p, h
    raise ArmtwinError(f"no approach point up to {1000 * approach:.0f} mm above the {what} {fmt_vec(point)} m is "
                       "reachable without a collision; expected room above it (try --approach)")


def plan_pick_place(twin, pick, place, *, home=None, bins: "int | tuple[int, int, int] | Grid" = DEFAULT_BINS,
                    tolerance=None, held_radius=None, approach=APPROACH_M, cache_dir=None, planner="shortest",
                    max_steps=10_000) -> TaskPlan:
    """Plan the task on ``twin`` (see the module docstring); raises ArmtwinError naming the point
    or leg that cannot be done. ``tolerance`` and ``held_radius`` (m) default to the robot
    family's task defaults (``Family.task_tolerance``, ``Family.task_held_radius``)."""
    from .table import build_table
    from .targets import check_task_points

    ps = twin.params
    tolerance = ps.family.task_tolerance if tolerance is None else float(tolerance)
    held_radius = ps.family.task_held_radius if held_radius is None else float(held_radius)
    pick, place = vec3(pick, "pick point"), vec3(place, "place point")
    home = ps.home if home is None else ps.check_q(home, what="home")
    if not approach > 0:
        raise ArmtwinError(f"approach height must be > 0 m; got {approach}")
    twin.set_held(None)
    if twin.in_collision(home):
        raise ArmtwinError(f"home {np.round(home, 4).tolist()} collides; expected a free joint state")
    check_task_points(twin, pick, place, held_radius)
    grid = bins if isinstance(bins, Grid) else Grid.for_robot(ps, bins)
    free_table = build_table(twin, grid, cache_dir=cache_dir)
    twin.set_held(held_radius)
    held_table = build_table(twin, grid, cache_dir=cache_dir)
    twin.set_held(None)
    legs: list[Leg] = []
    q = home
    heights = []
    for what, point, table, holding in (("pick point", pick, free_table, False), ("place point", place, held_table, True)):
        twin.set_held(held_radius if holding else None)
        pre, h = _above(twin, point, approach, what)
        heights.append(h)
        seg = segment_checker(twin)
        path = plan_path(table, goal_states(table, pre, tolerance), q, planner=planner, segment_collides=seg,
                         max_steps=max_steps)
        path_q = np.vstack([q, grid.q(path)])
        q_pre, refined = refine_ik(twin, path_q[-1], pre, max_move=REFINE_STEPS * grid.step_size)
        if refined:
            path_q = np.vstack([path_q, q_pre])
        stage = "pre-grasp" if not holding else "pre-place"
        legs.append(Leg(stage, path_q, held=holding, target=pre, refined=refined))
        down = _line(twin, q_pre, twin.tcp(q_pre), point, f"approach to the {what} {fmt_vec(point)} m")
        legs.append(Leg("approach" if not holding else "lower", down, held=holding, target=point))
        legs.append(Leg("grip" if not holding else "release", np.zeros((0, 3)), action="close" if not holding else "open",
                        held=holding, target=point))
        twin.set_held(None if holding else held_radius)
        up = down[::-1]
        seg_up = segment_checker(twin)
        if any(seg_up(a, b) for a, b in zip(up, up[1:])):
            raise ArmtwinError(f"the {'lift from' if not holding else 'retreat from'} the {what} {fmt_vec(point)} m "
                               "collides in the twin; expected room above it")
        legs.append(Leg("lift" if not holding else "retreat", up, held=not holding, target=twin.tcp(up[-1])))
        q = up[-1]
    twin.set_held(None)
    if free_table.collides[int(grid.nearest(home))]:
        raise ArmtwinError("the grid state nearest home collides; expected a free home (try more bins)")
    back = path_to_pose(free_table, q, home, planner=planner, segment_collides=segment_checker(twin),
                        max_steps=max_steps)
    legs.append(Leg("home", back, target=ps.tcp(home)))
    return TaskPlan(legs, pick, place, np.asarray(home, float), float(held_radius), (heights[0], heights[1]),
                    tolerance)


def pick_and_place(twin, pick, place, *, home=None, bins: "int | tuple[int, int, int] | Grid" = DEFAULT_BINS,
                   tolerance=None, held_radius=None, cache_dir=None, max_steps=10_000, approach=APPROACH_M,
                   planner="shortest"):
    """Plan and run the task on ``twin``; returns ``(stops, path_q)``.

    ``stops``: dicts with ``name``, ``action``, ``q``, ``tcp``, ``target``, ``tcp_error`` (m),
    ``steps`` (path points of the leg) and ``refined``, one per leg; ``path_q`` (N, 3): every
    joint state visited, for rendering.
    """
    plan = plan_pick_place(twin, pick, place, home=home, bins=bins, tolerance=tolerance, held_radius=held_radius,
                           approach=approach, cache_dir=cache_dir, max_steps=max_steps, planner=planner)
    return task_stops(twin, plan), plan.path_q()


def task_stops(twin, plan: TaskPlan) -> list[dict]:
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
