"""Pick-and-place's approach lines over every IK branch, and the planners of its legs.

The straight approach onto a pick or place point (and the lift or retreat back up) is one of the
arm's IK branches following the vertical line above the point (:func:`armtwin.rl.ik.approach_lines`,
every branch tracked from the point up). :func:`approach_options` tries every branch at the
asked height and, failing that, at half and a quarter of it, and keeps those whose whole line is
proven free in the twin segment by segment (:mod:`armtwin.rl.segment`) in both ways the task
moves along it — down without the object and up holding it at the pick point, down holding it
and up without it at the place point. A branch whose line another branch's collision would
refuse is not lost: each is judged on its own. None free is one error that says how much free
room above the point there is (the longest free stretch of any branch's line, from the point up).

The legs between the lines are planned by a :class:`LegPlanner`: :class:`TableLegs` on the
twin's tables (exact joint poses through :func:`armtwin.rl.paths.path_to_pose`), or the lattice
search where no table fits (:class:`armtwin.rl.lattice_plan.LatticeLegs`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import fmt_vec

from .ik import approach_lines

#: fractions of the asked approach height tried, in order
HEIGHT_FRACTIONS = (1.0, 0.5, 0.25)
#: IK seeds per approach line search (the home pose first)
LINE_SEEDS = 48


@dataclass(frozen=True)
class ApproachOption:
    """One free approach: ``q (M, n)`` from the top of the line (``height`` m above the point)
    down to the point, proven free going down and coming back up in the task's held states."""

    q: np.ndarray
    height: float

    @property
    def top(self) -> np.ndarray:
        return self.q[0]

    @property
    def bottom(self) -> np.ndarray:
        return self.q[-1]


class HeldSegments:
    """``free(q_a, q_b, held)``: the straight segment proven free in ``twin`` with the object
    held (``held`` True: a sphere of ``radius`` at the TCP) or not; verdicts cached."""

    def __init__(self, twin, radius: float):
        from .pickplace import segment_checker

        self.twin, self.radius = twin, float(radius)
        self.seg = segment_checker(twin)
        self._cache: dict[tuple, bool] = {}

    def hold(self, held: bool) -> None:
        self.twin.set_held(self.radius if held else None)

    def free(self, q_a, q_b, held: bool) -> bool:
        key = (bool(held), tuple(np.round(q_a, 12)), tuple(np.round(q_b, 12)))
        hit = self._cache.get(key)
        if hit is None:
            self.hold(held)
            hit = self._cache[key] = not self.seg(np.asarray(q_a, float), np.asarray(q_b, float))
        return hit

    def free_prefix(self, line: np.ndarray, held: bool) -> int:
        """How many segments of ``line`` (M, n; from the top down) are free from the bottom up."""
        k = 0
        for i in range(len(line) - 1, 0, -1):
            if not self.free(line[i], line[i - 1], held):
                break
            k += 1
        return k


def approach_options(twin, segments: HeldSegments, point, height: float, *, down_held: bool, up_held: bool,
                     what: str, prefer=None) -> list[ApproachOption]:
    """Every branch's free approach onto ``point`` (see the module docstring): the lines at
    ``height`` first, then at the shorter heights of :data:`HEIGHT_FRACTIONS`; within a height,
    the branches nearest ``prefer`` (default home) first. ArmtwinError with the free room above
    the point when none is free."""
    ps = twin.params
    model = ps.model()
    point = np.asarray(point, dtype=float)
    options: list[ApproachOption] = []
    room, followed = 0.0, 0
    for frac in HEIGHT_FRACTIONS:
        h = float(height) * frac
        lines = approach_lines(model, point, h, home=ps.home, n_seeds=LINE_SEEDS, prefer=prefer)
        followed = max(followed, len(lines))
        for line in lines:
            q = line.q
            if segments.free_prefix(q, down_held) == len(q) - 1 and segments.free_prefix(q, up_held) == len(q) - 1:
                options.append(ApproachOption(q=q, height=h))
            else:
                steps = min(segments.free_prefix(q, down_held), segments.free_prefix(q, up_held))
                if steps > 0 or _point_free(segments, q[-1], down_held, up_held):
                    room = max(room, float(line.points[len(q) - 1 - steps][2] - point[2]))
        if options and frac == HEIGHT_FRACTIONS[0]:
            break
    if options:
        return options
    where = f"the {what} {fmt_vec(point)} m"
    if followed == 0:
        raise ArmtwinError(f"no IK branch of {ps.name} can follow a vertical line up from {where} (out of reach, or "
                           f"no branch keeps the TCP on the line up to {1000 * height * HEIGHT_FRACTIONS[-1]:.0f} mm); "
                           "expected a point the arm reaches from above (try a smaller --approach)")
    raise ArmtwinError(f"no IK branch has a free vertical approach onto {where}: the free room above it is "
                       f"{1000 * room:.0f} mm (along the best of the {followed} IK branches that follow the line), "
                       f"less than the {1000 * height * HEIGHT_FRACTIONS[-1]:.0f} mm asked at the least (--approach "
                       f"{height:g} m, shortened down to a quarter); expected room above the point"
                       + (f" (try --approach {max(room, 0.001):.3f})" if room >= 0.001 else ""))


def _point_free(segments: HeldSegments, q, down_held: bool, up_held: bool) -> bool:
    return segments.free(q, q, down_held) and segments.free(q, q, up_held)


class LegPlanner(Protocol):
    """Plans the legs between the approach lines: a joint path from ``q_from`` to exactly ``q_to``
    (both rows included) with the object ``held`` or not; ArmtwinError when there is none."""

    def to_pose(self, q_from: np.ndarray, q_to: np.ndarray, held: bool) -> np.ndarray: ...


class TableLegs:
    """Legs on the twin's tables (one without and one with the held object), every segment off
    the grid proven free (:func:`armtwin.rl.paths.path_to_pose`)."""

    def __init__(self, segments: HeldSegments, free_table, held_table, *, planner: str = "shortest",
                 max_steps: int | None = None):
        self.segments, self.tables = segments, {False: free_table, True: held_table}
        self.planner, self.max_steps = planner, max_steps

    def to_pose(self, q_from, q_to, held: bool) -> np.ndarray:
        from .paths import path_to_pose

        self.segments.hold(held)
        return path_to_pose(self.tables[bool(held)], q_from, q_to, planner=self.planner,
                            segment_collides=self.segments.seg, max_steps=self.max_steps)
