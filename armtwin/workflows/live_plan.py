"""Plans that follow a self-correcting twin (``execute`` / ``pick-place --correct``, ``demo --online``).

A task is a list of :class:`Goal` s: a TCP ``target`` (planned on a table into the region around
it, then onto it by IK), an exact joint ``pose``, a straight TCP ``line`` (a task's approach,
lift, lower, retreat), a joint ``path`` planned elsewhere (followed as it is, joined from where
the arm stands) and a ``grip`` action. :class:`LivePlanner` plans each goal when it starts, on the
newest twin whose tables are filled (the :class:`~armtwin.workflows.self_correct.SelfCorrector`
refills them in the background), and drives it through the safety layer, whose twin is swapped
as soon as a corrected one is loaded. When a newer twin's tables are ready while the arm moves to a
target or a pose or along a path, the motion is stopped and the rest planned again from where the
arm stands (the remaining path). A straight line needs no table: as soon as the safety layer uses a
newer twin, the rest of the line is aimed again on that twin from where the arm stands, so that
the point an approach or a lowering ends at (where the gripper acts) is the newest twin's. A
gripper action is finished as it is. When the newest twin finds the rest of the path in collision
the arm stops and waits for that twin's tables before it plans again.

Where the point itself matters (a goal with ``dwell``: the end of an approach or a lowering, where
the gripper acts; a policy's goal) the arm rests there for ``dwell_s`` of its clock while the
correction goes on: the measurements at that pose pin down the TCP where it counts. When a newer
twin comes into use meanwhile, the arm is aimed again at the point by a straight line on it (no
table needed) and rests again, at most ``MAX_DWELLS`` times.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from armtwin.errors import ArmtwinError

__all__ = ["Goal", "GoalResult", "LivePlanner", "REAIMED", "REPLANNED", "Replan", "goals_from_plan"]

#: goal kinds whose motion is stopped and planned again when a newer twin's tables are ready
REPLANNED = ("target", "pose", "path")
#: goal kinds planned without a table: re-aimed as soon as the safety layer uses a newer twin
REAIMED = ("line",)
KINDS = ("target", "pose", "line", "path", "grip")
#: how often a goal with ``dwell`` is aimed again at its point after a newer twin came into use
MAX_DWELLS = 3


@dataclass
class Goal:
    """One step of a task (module docstring): ``kind`` one of ``target``, ``pose``, ``line``,
    ``path``, ``grip``; ``target`` a TCP point (m); ``q`` a joint pose; ``path`` a joint path
    planned on the first twin (used as it is while that twin plans); ``action`` ``close``/``open``;
    ``held``: the object is in the gripper meanwhile; ``tolerance`` of a target (m); ``dwell``:
    the arm rests at the point while the twin corrects itself, and is aimed again at it on a newer
    twin (module docstring)."""

    kind: str
    name: str
    target: np.ndarray | None = None
    q: np.ndarray | None = None
    path: np.ndarray | None = None
    action: str | None = None
    held: bool = False
    tolerance: float | None = None
    dwell: bool = False

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ArmtwinError(f"goal {self.name!r}: kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if self.dwell and self.target is None:
            raise ArmtwinError(f"goal {self.name!r}: dwell needs the goal's target point")


@dataclass
class GoalResult:
    """How a goal went: the twin ``version`` its last plan was made on, ``replans`` (motions
    stopped and planned again), arm-clock ``t_start``/``t_end`` (s), the TCP at the end
    (``tcp``: the measured one where the arm has a tracker, else the twin's at the measured
    joints) and its distance to the goal's target (``error_m``); ``skipped``: why it was not
    done (the twin could not plan it), else None."""

    name: str
    kind: str
    version: int = 0
    replans: int = 0
    t_start: float = 0.0
    t_end: float = 0.0
    tcp: list | None = None
    error_m: float | None = None
    points: int = 0
    skipped: str | None = None
    gripper: dict | None = None
    extra: dict = field(default_factory=dict)


class Replan(Exception):
    """Raised in the safety layer's per-cycle callback: the motion stops and is planned again."""


class LivePlanner:
    """Drive :class:`Goal` s on ``arm`` (a :class:`~armtwin.bridge.SafeArm` whose twin is the
    corrector's first slot) with plans on ``grid`` that follow ``corrector`` (module docstring).

    ``tolerance``: of target goals without their own (m); ``held_radius``: the object's (the
    tables with it are refilled too); ``gripper``: for grip goals; ``measure_tcp()``: the arm's
    TCP at the end of a goal (default: the twin's at the measured joints); ``on_sample(state,
    q_cmd)``: every cycle (the stream); ``skip_unreachable``: a goal the twin cannot plan is
    recorded as skipped instead of an error (the demo's provisional verdicts); ``cache_dir``:
    the first twin's tables; ``dwell_s``: how long (s of the arm's clock) the arm rests at a
    goal with ``dwell`` while the correction goes on (0: not at all)."""

    def __init__(self, arm, corrector, grid, *, tolerance: float, held_radius: float | None = None,
                 planner: str = "shortest", settle_tol: "float | np.ndarray" = 0.01, gripper=None, measure_tcp=None,
                 on_sample=None, skip_unreachable: bool = False, cache_dir=None, dwell_s: float = 1.0,
                 log: Callable[[str], None] | None = None):
        if not (np.isfinite(dwell_s) and 0.0 <= dwell_s <= 60.0):
            raise ArmtwinError(f"dwell_s is {dwell_s!r}; expected 0 to 60 s")
        if arm.twin is not corrector.slots[0]:
            raise ArmtwinError("the safety layer's twin must be the corrector's first slot (corrector.attach(twin))")
        self.arm, self.corr, self.swap = arm, corrector, corrector.slots[0]
        self.grid, self.tolerance, self.held_radius = grid, float(tolerance), held_radius
        self.planner, self.settle_tol = planner, settle_tol
        self.gripper, self.measure_tcp, self.on_sample = gripper, measure_tcp, on_sample
        self.skip_unreachable, self.cache_dir, self.dwell_s = skip_unreachable, cache_dir, float(dwell_s)
        self.log = log or (lambda text: None)
        self.results: list[GoalResult] = []
        self.helds = [None] if held_radius is None else [None, float(held_radius)]
        for h in self.helds:
            corrector.request_tables(grid, h)
        corrector.on_swap.append(self._swapped)
        self._goal: Goal | None = None
        self._planned = 0
        self._k = 0
        self._blocked = False
        self._candidates_version = -1

    # --- tables and twins --------------------------------------------------------------------------
    def prepare(self, tables: dict | None = None) -> None:
        """The first twin's tables: given (held radius -> Table), else filled here (cached)."""
        from armtwin.rl import build_table

        given = dict(tables or {})
        for h in self.helds:
            if h in given:
                self.corr.add_tables(0, {h: given[h]})
            elif self.corr.table(0, h) is None:
                self.swap.set_held(h)
                try:
                    self.corr.add_tables(0, {h: build_table(self.swap.current, self.grid, cache_dir=self.cache_dir,
                                                            progress=False)})
                finally:
                    self.swap.set_held(None)

    def _twin_of(self, version: int):
        if version == self.swap.version:
            return self.swap.current
        for v, twin in self.swap.retired:
            if v == version:
                return twin
        raise ArmtwinError(f"twin {version} is no longer loaded")

    def _radius(self, held: bool) -> float | None:
        return self.held_radius if held else None

    def _newest(self, held: bool) -> int:
        """The newest twin (not newer than the safety layer's) whose table for ``held`` is filled."""
        r = self._radius(held)
        ready = [v for v in self.corr.tables if v <= self.swap.version and self.corr.table(v, r) is not None]
        return max(ready, default=0)

    def _pair(self, held: bool):
        v = self._newest(held)
        table = self.corr.table(v, self._radius(held))
        if table is None:
            raise ArmtwinError("no table for the twin yet; expected prepare() before run()")
        if v > 0:
            self.swap.release(below=min(self._newest(h is not None) for h in self.helds))
        return v, self._twin_of(v), table

    def _hold_as(self, twin, held: bool) -> None:
        radius = self.held_radius if held else None
        if twin is self.swap.current:
            self.swap.set_held(radius)
        elif twin.held_radius != radius:
            twin.set_held(radius)

    # --- the per-cycle callback ----------------------------------------------------------------------
    def _on_state(self, state, q_cmd) -> None:
        self.corr.step(state)
        if self.on_sample is not None:
            self.on_sample(state, q_cmd)
        g = self._goal
        if g is not None and g.kind in REAIMED and self.swap.version > self._planned:
            raise Replan()
        if g is None or g.kind not in REPLANNED:
            return
        if g.kind == "path" and g.path is not None and q_cmd is not None:
            while self._k < len(g.path) and np.allclose(q_cmd, g.path[self._k], atol=1e-9, rtol=0.0):
                self._k += 1
        if self._blocked or self._newest(g.held) > self._planned:
            raise Replan()

    def _swapped(self, info: dict) -> None:
        """A new safety twin: does it find the rest of the current motion free?"""
        g, path = self._goal, getattr(self, "_path", None)
        if g is None or path is None or g.kind not in REPLANNED:
            return
        collides, _ = self.swap.current.check_batch(np.clip(path, self.arm.ps.lower, self.arm.ps.upper))
        if collides.any():
            self._blocked = True
            self.log(f"{g.name}: twin {info['version']} finds the rest of the planned path in collision at point "
                     f"{int(np.argmax(collides)) + 1} of {len(path)}; the arm stops until that twin's tables are filled")

    def _stand_by(self, done: Callable[[], bool], what: str, seconds: float = math.inf) -> bool:
        """Hold the arm, the correction going on, until ``done()`` (True) or for ``seconds`` of
        its clock (False); ``what`` it waits for names a loss of feedback meanwhile."""
        from armtwin.bridge.errors import BridgeFault

        arm = self.arm
        end = arm.backend.clock() + seconds
        while not done():
            if arm.backend.clock() >= end:
                return False
            t0 = arm.backend.clock()
            state = arm.read()
            if not state.valid:
                raise BridgeFault("timeout", f"no valid feedback while {what}")
            self.corr.step(state)
            arm.backend.sleep(arm.period - (arm.backend.clock() - t0))
        return True

    def _wait_for_tables(self, held) -> None:
        """Hold the arm (keep the correction going) until the newest twin's tables are ready."""
        self._stand_by(lambda: self._newest(held) >= self.swap.version, "waiting for the corrected twin's tables")
        self._blocked = False

    # --- planning ------------------------------------------------------------------------------------
    def _plan(self, g: Goal, version: int, twin, table, q, replans: int) -> np.ndarray:
        """The path of ``g`` from ``q`` on twin ``version``: the path planned on the first twin
        while that twin plans (joined from where the arm stands), else planned afresh."""
        from armtwin.rl.pickplace import line_path

        from .travel import path_from, path_to_pose, path_to_target

        if g.kind != "path" and g.path is not None and version == 0 and replans == 0:
            return path_from(twin, q, g.path, table=table, planner=self.planner)[0]
        if g.kind == "target":
            tol = self.tolerance if g.tolerance is None else g.tolerance
            return path_to_target(table, twin, q, g.target, tol, planner=self.planner)[0]
        if g.kind == "pose":
            return path_to_pose(table, twin, q, g.q, planner=self.planner)
        if g.kind == "line":
            if g.target is None:
                raise ArmtwinError(f"{g.name}: a straight line needs its target point")
            return line_path(twin, q, g.target, f"{g.name} to {np.round(g.target, 4).tolist()} m")
        assert g.path is not None
        rest = g.path[min(self._k, len(g.path) - 1):]
        path = path_from(twin, q, rest, table=table, planner=self.planner)[0]
        collides, _ = twin.check_batch(np.clip(path, self.arm.ps.lower, self.arm.ps.upper))
        if collides.any():
            i = int(np.argmax(collides))
            raise ArmtwinError(f"{g.name}: the path's point {i + 1} of {len(path)} collides in twin {version} "
                               f"({', '.join('-'.join(p) for p in twin.contacts(path[i]))}); expected a path the "
                               "corrected twin finds free")
        return path

    def _candidates(self, version: int, twin, table, q) -> None:
        """Offer the corrector the grid states reachable from where the arm stands (once per twin)."""
        from .travel import reachable_from

        if version == self._candidates_version:
            return
        self._candidates_version = version
        try:
            reach = np.flatnonzero(reachable_from(table, twin, q) & ~table.collides)
        except ArmtwinError:
            return
        if len(reach):
            pick = np.linspace(0, len(reach) - 1, min(len(reach), 400)).astype(int)
            self.corr.set_candidates(table.grid.q(reach[pick]), f"grid states reachable from where the arm stands "
                                                                f"(twin {version})")

    # --- running ------------------------------------------------------------------------------------
    def _arm_q(self) -> np.ndarray:
        from .travel import arm_q

        q = arm_q(self.arm)
        return np.clip(q, self.arm.ps.lower, self.arm.ps.upper)

    def _tcp(self) -> np.ndarray:
        if self.measure_tcp is not None:
            return np.asarray(self.measure_tcp(), dtype=float)
        return np.asarray(self.swap.current.tcp(self._arm_q()), dtype=float)

    def run(self, goals) -> list[GoalResult]:
        """Drive every goal in order; returns their results (also in :attr:`results`)."""
        if self.corr.table(0, None) is None:
            self.prepare()
        arm = self.arm
        previous = arm.on_state
        arm.on_state = self._on_state
        try:
            for g in goals:
                self.results.append(self._run(g))
        finally:
            arm.on_state = previous
            self.swap.set_held(None)
        return self.results

    def _run(self, g: Goal) -> GoalResult:
        from armtwin.bridge import execute_path

        clock = self.arm.backend.clock
        res = GoalResult(g.name, g.kind, t_start=float(clock()))
        if g.kind == "grip":
            return self._grip(g, res)
        self._k = 0
        previous = None
        while True:
            q = self._arm_q()
            if self._blocked:
                self._wait_for_tables(g.held)
            version, twin, table = self._pair(g.held)
            self._candidates(version, twin, table, q)
            if g.kind in REAIMED:                       # no table needed: the safety layer's twin
                version, twin = self.swap.version, self.swap.current
            self._hold_as(twin, g.held)
            try:
                path = self._plan(g, version, twin, table, q, res.replans)
            except ArmtwinError as exc:
                why = str(exc).split("; expected", 1)[0]
                if previous is not None and not self._blocked:
                    # the newer twin cannot plan the rest: keep to the plan the arm was on (the safety
                    # layer checks every command of it on the newest twin)
                    k = int(np.argmin(np.linalg.norm(previous - q, axis=1)))
                    path = np.vstack([q, previous[k:]])
                    res.extra["kept_plan"] = why
                    self.log(f"{g.name}: twin {version} cannot plan the rest ({why}); the arm keeps to its plan")
                elif self.skip_unreachable:
                    res.skipped, res.version = why, version
                    self.log(f"{g.name}: twin {version} cannot plan it ({why}); skipped")
                    break
                else:
                    raise
            finally:
                self._hold_as(self.swap.current, g.held)
            previous = path
            self._goal, self._planned, self._path = g, version, path
            res.version, res.points = version, res.points + len(path)
            try:
                execute_path(self.arm, path, settle_tol=self.settle_tol)
                break
            except Replan:
                res.replans += 1
                if g.kind in REAIMED:
                    self.log(f"{g.name}: twin {self.swap.version} is in use; the rest of the line is aimed again "
                             "from where the arm stands")
                else:
                    self.log(f"{g.name}: twin {self._newest(g.held)}'s tables are ready; the rest of the motion is "
                             "planned again from where the arm stands")
            finally:
                self._goal, self._path = None, None
        if res.skipped is None and g.dwell and self.dwell_s > 0:
            self._dwell(g, res)
        res.t_end = float(clock())
        if res.skipped is None:
            self.arm.backend.sleep(0.1)                 # come to rest before the TCP is taken
            tcp = self._tcp()
            res.tcp = [float(v) for v in tcp]
            aim = g.target if g.target is not None else (self.swap.current.tcp(g.q) if g.q is not None else None)
            if aim is not None:
                res.error_m = float(np.linalg.norm(tcp - np.asarray(aim, dtype=float)))
        return res

    def _dwell(self, g: Goal, res: GoalResult) -> None:
        """Rest at ``g``'s point while the twin corrects itself; aim again at it by a straight line
        on each newer twin that comes into use meanwhile (module docstring)."""
        from armtwin.bridge import execute_path
        from armtwin.rl.pickplace import line_path

        assert g.target is not None
        res.extra["dwells"] = 0
        for _ in range(MAX_DWELLS):
            version = self.swap.version
            if not self._stand_by(lambda v=version: self.swap.version != v, "the arm rests at its goal", self.dwell_s):
                return
            line = Goal("line", g.name, target=g.target, held=g.held)
            while True:
                version = self.swap.version
                self._hold_as(self.swap.current, g.held)
                try:
                    path = line_path(self.swap.current, self._arm_q(), g.target,
                                     f"{g.name} to {np.round(g.target, 4).tolist()} m")
                except ArmtwinError as exc:
                    self.log(f"{g.name}: twin {version} cannot aim again at the point ({exc}); the arm stays")
                    return
                self.log(f"{g.name}: twin {version} is in use; the arm is aimed again at the point")
                self._goal, self._planned, self._path = line, version, path
                res.version, res.replans, res.points = version, res.replans + 1, res.points + len(path)
                res.extra["dwells"] += 1
                try:
                    execute_path(self.arm, path, settle_tol=self.settle_tol)
                    break
                except Replan:
                    continue
                finally:
                    self._goal, self._path = None, None

    def _grip(self, g: Goal, res: GoalResult) -> GoalResult:
        if self.gripper is None:
            raise ArmtwinError(f"{g.name}: a gripper action needs a gripper")
        self.arm.backend.sleep(0.1)                     # come to rest before the gripper acts
        tcp = self._tcp()
        res.tcp = [float(v) for v in tcp]
        if g.target is not None:
            res.error_m = float(np.linalg.norm(tcp - np.asarray(g.target, dtype=float)))
        state = self.gripper.close_grip() if g.action == "close" else self.gripper.open_grip()
        event: dict[str, Any] = {"action": g.action, "state": state, "tcp": res.tcp}
        sim_events = getattr(self.gripper, "events", None)
        if sim_events and sim_events[-1].get("grasped") is not None:
            event["grasped"] = bool(sim_events[-1]["grasped"])
        res.gripper = event
        self.swap.set_held(self.held_radius if g.action == "close" else None)
        res.t_end = float(self.arm.backend.clock())
        return res


def goals_from_plan(plan) -> list[Goal]:
    """The :class:`Goal` s of a planned pick-and-place (:class:`~armtwin.rl.pickplace.TaskPlan`):
    the pre-grasp and pre-place as targets, the approach, lift, lower and retreat as straight
    lines, grip and release, home as a pose; each with the path planned on the first twin; the
    leg before a gripper action dwells at its point."""
    kinds = {"pre-grasp": "target", "pre-place": "target", "approach": "line", "lift": "line", "lower": "line",
             "retreat": "line", "home": "pose"}
    goals = []
    legs = list(plan.legs)
    for i, leg in enumerate(legs):
        if leg.action is not None:
            goals.append(Goal("grip", leg.name, target=leg.target, action=leg.action, held=leg.held))
        else:
            kind = kinds.get(leg.name, "path")
            before_grip = i + 1 < len(legs) and legs[i + 1].action is not None and leg.target is not None
            goals.append(Goal(kind, leg.name, target=leg.target, q=plan.home if kind == "pose" else None,
                              path=np.asarray(leg.path_q, dtype=float), held=leg.held, tolerance=plan.tolerance,
                              dwell=before_grip))
    return goals
