"""``armtwin/PickPlace-v0``: go to a pick point, then carry a held sphere to a place point."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

from ..planners import FAILURE, NEUTRAL, SUCCESS
from ..transitions import outcomes
from .base import TableEnv, _positive, as_xyz, sparse_rewards
from .defaults import DEFAULT_BINS, resolve

_PICK_RGBA = (1.0, 0.55, 0.0, 1.0)
_PLACE_RGBA = (0.15, 0.35, 0.95, 1.0)


class PickPlaceEnv(TableEnv):
    """Go to a pick point, grip, and carry the held object to a place point without colliding.

    ## Description
    The task of the paper's pick-and-place demo on the twin's tables (see ReachEnv for the
    grid and the toy_text model ``P``). An environment state is ``phase * S + s``: ``s`` the
    flat grid index of the joint state (``S = bins**nq``), ``phase`` 0 while going to the pick
    point and 1 while carrying. Phase 0 uses the table of the bare arm; phase 1 the table built
    with a sphere of ``held_radius`` held at the TCP (it collides with the scene's obstacles).

    ## Action Space
    ``Discrete(2 nq)`` (6 for the built-in arms), as in ReachEnv: action ``2*j + k`` moves joint ``j`` one bin down (k = 0)
    or up (k = 1); a move off the grid leaves the state unchanged.

    ## Observation Space
    Chosen by ``observation``; fully observed in every mode.

    - ``"index"`` (default): ``Discrete(2 S)``, the environment state ``phase * S + s``.
    - ``"joints"``: ``Box(float32, (nq + 10,))`` (13 for the built-in arms): the joint values normalised to [-1, 1] over
      the grid's range, the current TCP (m), the current target (m: the pick point in phase 0,
      the place point in phase 1) — the nine entries of ReachEnv's observation — then the phase
      (0.0 or 1.0) and the place point (m). Metre entries are bounded by the box of every grid
      TCP widened by ``tolerance`` + 1 mm.
    - ``"onehot"``: ``Box(float32, (2 S,))``, 1 at the environment state.

    ## Rewards
    Outcomes: in phase 0 a collision-free move into the pick region (TCP within ``tolerance`` of
    ``pick``) switches to phase 1 (reward ``pick_reward``, default 0, not terminal) — unless the
    held sphere would collide there, which is a failure; any move into collision is a failure.
    In phase 1, a move into the place region is the success; collisions (arm or held sphere)
    are failures; other moves are neutral.

    - ``reward="sparse"`` (default): ``rewards = (success, failure, neutral)``, default
      ``(1, -1, 0)``, and ``pick_reward`` for the phase switch.
    - ``reward="dense"``: the sparse reward plus potential-based shaping exactly as in
      ReachEnv, ``Phi(s) = success - shaping * d(s)`` with ``d`` the metres still to cover and
      potential 0 after a terminal transition. ``distance="route"`` (default): the shortest
      collision-free TCP route to the success, through the pick region in phase 0 (the phase
      switch is a move of the route); ``distance="straight"``: ``|tcp - pick| + |pick - place|``
      in phase 0, ``|tcp - place|`` in phase 1. Neutral moves and the phase switch earn
      ``r + gamma Phi(s') - Phi(s)``, the success and failures ``r - Phi(s)``; the optimal
      policies are those of the sparse rewards for the discount ``gamma`` (default 0.99).

    ## Starting State
    Phase 0 at a collision-free grid state outside the pick region, drawn uniformly with the
    seeded generator; ``start`` fixes it. ``reset(options=...)`` takes ``"start"`` (an
    environment state ``phase * S + s`` or joint values for phase 0; for this reset), ``"pick"``
    and ``"place"`` (x, y, z; ``"goal"`` is a synonym of ``"place"``), which replace the points
    and ``P`` from this reset on, and ``"solvable"``: ``solvable=True`` (keyword, or option for
    one reset) draws only starts from which the whole task can be completed.

    ## Episode End
    - Termination: the success (placing) or a failure.
    - Truncation: after ``max_episode_steps`` of the registration (400 for
      ``armtwin/PickPlace-v0``); the class itself never truncates.

    ``info`` holds ``state``, ``q``, ``tcp``, ``phase`` and, after a step, ``is_success``.

    ## Target regions and the exact final steps
    As in ReachEnv: the pick and place regions take the approach states (the free states that
    join a free IK branch of the point on a proven-free straight segment; at the place point with
    the held sphere) where a tolerance region holds none a start can use; ``exact=True`` makes
    them the approach states alone, and the step that picks and the step that places carry the
    exact final step in ``info`` (``exact_q``, ``exact_tcp``, ``exact_error_m``).

    ## Arguments
    ```python
    gym.make("armtwin/PickPlace-v0", robot="hebi-rrr", scene="default", bins=16, pick=None,
             place=None, tolerance=None, held_radius=None, start=None, observation="index",
             reward="sparse", rewards=(1.0, -1.0, 0.0), pick_reward=0.0, gamma=0.99,
             shaping=None, distance="route", render_mode=None, width=160, height=120,
             cache_dir=None, solvable=False, exact=False)
    ```
    ``pick``, ``place``, ``tolerance`` and ``held_radius`` (m) default per robot family
    (``FAMILY_DEFAULTS``); targets that cannot be reached raise ArmtwinError at construction.
    The rest as in ReachEnv; frames show the pick point (orange), the place point (blue), the
    held sphere while carrying, and the TCP trail.

    ## Version History
    - v0: initial version. Added later without changing v0's defaults: ``observation``,
      ``reward``, ``gamma``, ``shaping``, ``distance``, ``width``, ``height``, ``solvable``, ``exact``, reset options,
      per-family defaults, ``info["state"]``/``info["is_success"]``, the step limit on the registration, and the
      approach states in the target regions where a tolerance region holds none a start can use.
    """

    _OPTION_KEYS = ("start", "pick", "place", "goal")

    def __init__(self, robot: Any = "hebi-rrr", scene: Any = "default", bins: Any = DEFAULT_BINS,
                 pick: ArrayLike | None = None, place: ArrayLike | None = None, tolerance: float | None = None,
                 held_radius: float | None = None, start: Any = None, observation: str = "index",
                 reward: str = "sparse", rewards: Sequence[float] = (1.0, -1.0, 0.0), pick_reward: float = 0.0,
                 gamma: float = 0.99, shaping: float | None = None, distance: str = "route",
                 render_mode: str | None = None, width: int = 160, height: int = 120, cache_dir: Any = None,
                 solvable: bool = False, exact: bool = False):
        self._configure(robot, scene, bins, observation=observation, reward=reward, rewards=rewards,
                        gamma=gamma, distance=distance, render_mode=render_mode, width=width, height=height,
                        solvable=solvable, exact=exact)
        try:
            from ..table import build_table

            fam = self.family
            self.tolerance = _positive(resolve(fam, "tolerance", tolerance), "tolerance")
            self.held_radius = _positive(resolve(fam, "held_radius", held_radius), "held_radius")
            self._shaping_arg = None if shaping is None else _positive(shaping, "shaping", "reward per m", zero_ok=True)
            self.pick_reward = float(pick_reward)
            if not np.isfinite(self.pick_reward):
                raise ArmtwinError(f"pick_reward must be a finite number; got {pick_reward!r}")
            self.table = build_table(self.twin, self.grid, cache_dir=cache_dir)
            self.twin.set_held(self.held_radius)
            try:
                self.table_held = build_table(self.twin, self.grid, cache_dir=cache_dir)
            finally:
                self.twin.set_held(None)
            self._tcp_cloud = self.table.tcp
            self._set_points(resolve(fam, "pick", pick), resolve(fam, "place", place))
            self.start = None if start is None else self._parse_start(start)
            self.observation_space = self._make_observation_space(("m", "m", "phase", "m"))
        except BaseException:
            self.close()
            raise

    def _set_points(self, pick, place) -> None:
        from ..targets import check_task_points

        pick, place = as_xyz(pick, "pick point"), as_xyz(place, "place point")
        check_task_points(self.twin, pick, place, self.held_radius)    # as pick-place checks them
        name = self.twin.params.name
        what = f"pick {np.round(pick, 4).tolist()} / place {np.round(place, 4).tolist()} for {name}"
        from .exact import regions

        where = (f"pick point {np.round(pick, 4).tolist()} for {name}",
                 f"place point {np.round(place, 4).tolist()} for {name} (holding a {self.held_radius:g} m sphere)")
        its = (regions(self.twin, self.table, pick, self.tolerance, self.exact, "pick point"),
               regions(self.twin, self.table_held, place, self.tolerance, self.exact, "place point",
                       held_radius=self.held_radius))
        picked: list = [None, None]
        for attempt in range(2):         # the tolerance regions, then with the approach states
            for k in (0, 1):
                try:
                    picked[k] = next(its[k])
                except StopIteration:
                    pass
                except ArmtwinError as exc:
                    if picked[k] is None:
                        raise ArmtwinError(f"{where[k]}: {exc}") from None
            try:
                self._install_points(pick, place, what, picked[0], picked[1])
                return
            except ArmtwinError:
                if attempt == 1 or self.exact:
                    raise

    def _install_points(self, pick, place, what, pick_region, place_region) -> None:
        (pick_mask, pick_approach), (place_mask, place_approach) = pick_region, place_region
        S = self.grid.n_states
        out0 = outcomes(self.table, pick_mask)
        out1 = outcomes(self.table_held, place_mask)
        ns0 = self.table.next_state.astype(np.int64)
        picked = out0 == SUCCESS
        held_hits = picked & self.table_held.collides[ns0]
        is_pick = picked & ~held_hits
        if not is_pick.any():
            raise ArmtwinError(f"{what}: the pick region cannot be entered with the held sphere free of "
                               "collisions; expected a pick point clear of obstacles")
        ns = np.concatenate([np.where(is_pick, ns0 + S, ns0), self.table_held.next_state.astype(np.int64) + S])
        oc = np.concatenate([np.where(is_pick, NEUTRAL, np.where(held_hits, FAILURE, out0)), out1]).astype(np.int8)
        base = sparse_rewards(oc, self.rewards)
        base[:S][is_pick] = self.pick_reward
        tcp = self.table.tcp.astype(np.float64)
        straight = np.concatenate([np.linalg.norm(tcp - pick, axis=1) + np.linalg.norm(pick - place),
                                   np.linalg.norm(tcp - place, axis=1)])
        starts = np.concatenate([~self.table.collides & ~pick_mask, np.zeros(S, dtype=bool)])
        self._install(ns, oc, base, np.vstack([tcp, tcp]), straight, starts, what)
        self.pick, self.place = pick, place
        self.pick_mask, self.place_mask, self._is_pick = pick_mask, place_mask, is_pick
        self.approach = (pick_approach, place_approach)

    def _exact_step(self, s: int, a: int, s2: int) -> dict:
        from .exact import exact_info

        S = self.grid.n_states
        if s < S and self._is_pick[s, a]:
            return exact_info(self.approach[0], s2 - S, self.twin.params.tcp)
        if s >= S and self._oc[s, a] == SUCCESS:
            return exact_info(self.approach[1], s2 - S, self.twin.params.tcp)
        return {}

    def _apply_targets(self, options: dict) -> None:
        if options.get("goal") is not None and options.get("place") is not None:
            raise ArmtwinError("reset options 'goal' and 'place' name the same point; give one of them")
        pick = options.get("pick")
        place = options.get("place", options.get("goal"))
        if pick is not None or place is not None:
            self._set_points(self.pick if pick is None else pick, self.place if place is None else place)

    def _phase(self, s: int) -> int:
        return int(s >= self.grid.n_states)

    def _collides(self, s: int) -> bool:
        S = self.grid.n_states
        return bool(self.table_held.collides[s - S] if s >= S else self.table.collides[s])

    def _tcp(self, s: int) -> np.ndarray:
        return self.table.tcp[s % self.grid.n_states].astype(np.float64)

    def _features(self, s: int) -> np.ndarray:
        phase = self._phase(s)
        g = s % self.grid.n_states
        target = self.place if phase else self.pick
        return np.concatenate([self._q_normalised(g), self.table.tcp[g], target, [float(phase)],
                               self.place]).astype(np.float32)

    def _info_extra(self, s) -> dict:
        return {"phase": self._phase(s)}

    def _held_radius_at(self, s) -> float | None:
        return self.held_radius if self._phase(s) else None

    def _target_markers(self) -> list:
        return [(self.pick, _PICK_RGBA), (self.place, _PLACE_RGBA)]


__all__ = ["PickPlaceEnv"]
