"""``armtwin/Reach-v0``: move the TCP into a goal region, on the twin's transition table."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError

from ..planners import SUCCESS
from ..transitions import outcomes
from .base import TableEnv, _positive, as_xyz, sparse_rewards
from .defaults import DEFAULT_BINS, resolve

_GOAL_RGBA = (0.1, 0.8, 0.2, 1.0)


class ReachEnv(TableEnv):
    """Move the TCP of a robot arm into a goal region without colliding.

    ## Description
    The robot's joint space is a grid of ``bins`` values per joint over its joint limits; the
    twin (headless PyBullet) has checked every grid state and every move between neighbours for
    self- and obstacle collision once, at construction (the table is cached on disk). The
    dynamics are a table lookup, deterministic and exact: ``env.unwrapped.P[s][a] ==
    [(1.0, next_s, reward, terminated)]`` as in Gymnasium's toy_text, so value/policy
    iteration and tabular Q-learning written for FrozenLake run unchanged, and
    :mod:`armtwin.rl.planners` solves ``env.unwrapped.transition_arrays()`` exactly. ``P`` is
    indexed by environment states (``info["state"]``, ``env.unwrapped.state``) in every
    observation mode; ``env.unwrapped.observe(s)`` is the observation of state ``s``.

    ## Action Space
    ``Discrete(2 nq)`` for a robot of ``nq`` joints (``Discrete(6)`` for the built-in arms):
    action ``2*j + k`` moves joint ``j`` (0..nq-1, base to tip) one grid bin down (``k = 0``) or
    up (``k = 1``). A move off the grid leaves the state unchanged.

    ## Observation Space
    Chosen by ``observation``; the state is fully observed in every mode.

    - ``"index"`` (default): ``Discrete(S)``, the flat grid index ``s`` of the joint state,
      ``S = bins**nq`` (``np.ravel_multi_index``, joint 1 varying slowest). For tabular methods.
    - ``"joints"``: ``Box(float32, (nq + 6,))`` (9 for the built-in arms): the ``nq`` joint
      values normalised to [-1, 1] over the
      grid's range (``2 (q - lower) / (upper - lower) - 1``), then the current TCP (x, y, z) and
      the goal (x, y, z), in metres in the robot's base frame. The metre entries are bounded by
      the box of every grid TCP widened by ``tolerance`` + 1 mm. For function approximation.
    - ``"onehot"``: ``Box(float32, (S,))``, 1 at the state's index, 0 elsewhere.

    ## Rewards
    Every transition ``(s, a) -> s'`` has an outcome: **success** when ``s'`` is a collision-free
    state whose TCP lies within ``tolerance`` of the goal (a move into the goal region, from
    anywhere, also from a goal state), **failure** when ``s'`` collides or the motion from ``s``
    to ``s'`` collides, **neutral** otherwise (also a stay at the grid's edge).

    - ``reward="sparse"`` (default): ``rewards = (success, failure, neutral)``, default
      ``(1, -1, 0)``.
    - ``reward="dense"``: the sparse reward plus potential-based shaping (Ng, Harada & Russell,
      1999) with the potential ``Phi(s) = success - shaping * d(s)`` and potential 0 after a
      terminal transition. ``d(s)`` is the distance (m) still to go: with ``distance="route"``
      (default) the length of the shortest collision-free route of the TCP from ``s`` into the
      goal region over the grid's moves (each move counts the straight distance its TCP
      travels; states without a route get the table's longest route), with
      ``distance="straight"`` the straight-line distance from the TCP to the goal. Per
      transition, with ``gamma`` the env's discount::

          neutral move:  neutral + shaping * (d(s) - gamma * d(s')) - (1 - gamma) * success
          success:       success - Phi(s) = shaping * d(s)
          collision:     failure - Phi(s) = failure - success + shaping * d(s)

      A move earns ``shaping`` per metre of progress towards the goal, less a step cost of
      ``(1 - gamma) * success``; the success bonus is credited in advance through the
      potential. The route distance leads around obstacles, the straight one into the dead
      ends behind them (in the default scenes PPO learns the task with the first and not with
      the second: docs/planning.md). ``shaping`` (reward per m) defaults to ``success`` over
      the largest distance to go of the table (recomputed for a new goal): then ``0 <= Phi <=
      success``, so a collision never scores above ``failure`` and a stay never pays
      (``env.unwrapped.shaping`` and ``env.unwrapped.potential`` hold the values in use).

      Because the potential telescopes, ``Q_dense(s, a) = Q_sparse(s, a) - Phi(s)`` for every
      policy: the two reward modes have the same greedy actions and the same optimal policies
      (the planner's policy on the sparse table is optimal for the dense rewards too). This
      holds for the discount ``gamma`` the shaping was built with (``env.unwrapped.gamma``,
      default 0.99, the usual deep-RL discount): learn with the same discount. The sparse
      optimal policies (shortest collision-free paths for the default rewards) do not depend
      on ``gamma``.

    ## Starting State
    A collision-free grid state outside the goal region, drawn uniformly with the env's seeded
    generator (``reset(seed=...)``); ``start`` fixes it for every reset. Some free states cannot
    reach the goal at all (walled in by obstacles: 6.5 % of hebi-rrr's at the default goal and 16
    bins); ``solvable=True`` draws only from the states that can
    (``env.unwrapped.solvable_starts``), which a learner's success rate is fairly measured on.
    ``reset(options=...)`` takes ``"start"`` (a state index or joint values, the nearest grid
    state is used; for this reset), ``"goal"`` (x, y, z: replaces the goal and ``P`` from this
    reset on) and ``"solvable"`` (True or False: overrides the keyword for this reset).

    ## Episode End
    - Termination: a success or a failure transition.
    - Truncation: after ``max_episode_steps`` steps of the registration (200 for
      ``armtwin/Reach-v0``; ``gym.make(..., max_episode_steps=N)`` changes it). The class itself
      never truncates.

    ``info`` holds ``state`` (index into ``P``), ``q`` (joint values), ``tcp`` (m) and, after a
    step, ``is_success``.

    ## Goal region and the exact final step
    The goal region is the free states within ``tolerance`` of the goal. Where that holds no
    state (a coarse grid: 10 bins for hebi-rrr's default goal), or none that a free start reaches,
    it also takes the states that join a free IK branch of the goal on a straight segment the twin
    proves free (:mod:`armtwin.rl.approach`), so the goal is accepted at any bins that can
    represent a path to it. ``exact=True``: the region is those approach states alone, and a
    success step ends *at* the goal: ``info["exact_q"]`` is the IK branch the entered state joins
    on that segment, ``info["exact_tcp"]`` its TCP and ``info["exact_error_m"]`` the error (the
    IK tolerance, at most 0.5 mm, not the grid's resolution); ``render()`` then draws the arm
    there. ``env.unwrapped.approach`` is the approach (None while the tolerance region serves).

    ## Arguments
    ```python
    gym.make("armtwin/Reach-v0", robot="hebi-rrr", scene="default", bins=16, goal=None,
             tolerance=None, start=None, observation="index", reward="sparse",
             rewards=(1.0, -1.0, 0.0), gamma=0.99, shaping=None, distance="route",
             render_mode=None, width=160, height=120, cache_dir=None, solvable=False, exact=False)
    ```
    - ``robot``: a built-in robot name (``hebi-rrr``, ``makeblock-rrp``), a robot TOML path, a
      URDF path (its default chain; a :class:`~armtwin.urdf.UrdfRobot` for another), a
      ParameterSet or a UrdfRobot. ``scene``: a scene name (``"default"``: the family's default scene,
      ``"none"``), a scene TOML path or a Scene. ``bins``: grid values per joint (one int or three).
    - ``goal`` (m) and ``tolerance`` (m): default per robot family (``FAMILY_DEFAULTS``; a URDF
      robot has no default goal: give one); a goal that no collision-free start can reach raises
      ArmtwinError at construction.
    - ``observation``, ``reward``, ``rewards``, ``gamma``, ``shaping`` (None: the default
      above), ``distance``: see above.
    - ``render_mode="rgb_array"``: ``render()`` returns a ``(height, width, 3)`` uint8 frame from
      the twin: the arm, the goal (green sphere) and the TCP trail of the episode (magenta dots),
      from a fixed camera that keeps every reachable TCP in the picture.
    - ``cache_dir``: where transition tables are cached (None: the default cache, False: none).
    - ``solvable``: draw random starts only where the goal can be reached (see above).
    - ``exact``: the goal region of the exact final approach, and the exact final step (see above).

    ## Version History
    - v0: initial version. Added later without changing v0's defaults: the ``observation``,
      ``reward``, ``gamma``, ``shaping``, ``distance``, ``width``, ``height``, ``solvable`` and ``exact`` keywords, reset options,
      per-family default goals, ``info["state"]``/``info["is_success"]``, the step limit
      moved from the class onto the registration, and the approach states in the goal region
      where the tolerance region holds none a start reaches (such a goal raised before).
    """

    _OPTION_KEYS = ("start", "goal")

    def __init__(self, robot: Any = "hebi-rrr", scene: Any = "default", bins: Any = DEFAULT_BINS,
                 goal: ArrayLike | None = None, tolerance: float | None = None, start: Any = None,
                 observation: str = "index", reward: str = "sparse", rewards: Sequence[float] = (1.0, -1.0, 0.0),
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
            self._shaping_arg = None if shaping is None else _positive(shaping, "shaping", "reward per m", zero_ok=True)
            self.table = build_table(self.twin, self.grid, cache_dir=cache_dir)
            self._tcp_cloud = self.table.tcp
            self._set_goal(resolve(fam, "goal", goal))
            self.start = None if start is None else self._parse_start(start)
            self.observation_space = self._make_observation_space(("m", "m"))
        except BaseException:
            self.close()
            raise

    def _set_goal(self, goal) -> None:
        from ..targets import check_target
        from .exact import first_region, regions

        goal = as_xyz(goal, "goal")
        check_target(self.twin, goal, "goal")          # clear of the obstacles, reachable freely: as train's
        what = f"goal {np.round(goal, 4).tolist()} for {self.twin.params.name}"
        tcp = self.table.tcp.astype(np.float64)

        def install(mask):
            out = outcomes(self.table, mask)
            self._install(self.table.next_state, out, sparse_rewards(out, self.rewards), tcp,
                          np.linalg.norm(tcp - goal, axis=1), ~self.table.collides & ~mask, what)
            return out

        try:
            mask, approach = first_region(regions(self.twin, self.table, goal, self.tolerance, self.exact, "goal"),
                                          install)
        except ArmtwinError as exc:
            raise ArmtwinError(exc if str(exc).startswith(what) else f"{what}: {exc}") from None
        self.goal, self.goal_mask, self.outcome, self.approach = goal, mask, outcomes(self.table, mask), approach

    def _apply_targets(self, options: dict) -> None:
        if options.get("goal") is not None:
            self._set_goal(options["goal"])

    def _collides(self, s: int) -> bool:
        return bool(self.table.collides[s])

    def _exact_step(self, s: int, a: int, s2: int) -> dict:
        from .exact import exact_info

        return exact_info(self.approach, s2, self.twin.params.tcp) if self._oc[s, a] == SUCCESS else {}

    def _tcp(self, s: int) -> np.ndarray:
        return self.table.tcp[s].astype(np.float64)

    def _features(self, s: int) -> np.ndarray:
        return np.concatenate([self._q_normalised(s), self.table.tcp[s], self.goal]).astype(np.float32)

    def _target_markers(self) -> list:
        return [(self.goal, _GOAL_RGBA)]


__all__ = ["ReachEnv"]
