"""What both table environments share: the twin and its grid, the observation and reward modes,
the exact model ``P``, seeded resets with options, and frames drawn by the twin.

A subclass describes its task by arrays over its ``n`` states and hands them to
:meth:`TableEnv._install`: next states ``(n, A)``, outcomes ``(n, A)`` (SUCCESS, FAILURE,
NEUTRAL; ``A = 2 nq`` actions for a robot of ``nq`` joints), the sparse rewards ``(n, A)``, the
TCP of every state ``(n, 3)`` and its straight
distance to the target ``(n,)`` in metres (for the dense reward's potential, see
:mod:`.shaping`), and the default start states ``(n,)``. Everything a learner sees (``step``,
``P``, observations) is derived from those arrays, so ``step`` and ``P`` agree in every mode;
``env.potential`` is the dense reward's potential ``(n,)`` (None for sparse rewards).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike
from gymnasium import spaces

from armtwin.errors import ArmtwinError
from armtwin.twin.camera import FOV_DEG, fit_camera
from armtwin.urdf import ParameterSet, UrdfRobot, load_robot

from ..grid import Grid
from ..planners import FAILURE, NEUTRAL, SUCCESS, shortest_path
from .shaping import DISTANCES, route_distance

if TYPE_CHECKING:
    from armtwin.twin import Twin

OBSERVATIONS = ("index", "joints", "onehot")
REWARD_MODES = ("sparse", "dense")
#: the trail drawn by ``render`` holds at most this many TCP positions per episode
MAX_TRAIL = 1000
_TRAIL_RGBA = (0.85, 0.2, 0.85, 1.0)


def as_xyz(value: Any, what: str) -> np.ndarray:
    """Three finite numbers (m) as a float array, or ArmtwinError naming ``what``."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ArmtwinError(f"{what} must be three finite numbers x y z (m); got {value!r}")
    return arr


def _flag(value, what: str) -> bool:
    """``value`` as a bool, or ArmtwinError (a string "False" is not a flag)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ArmtwinError(f"{what} must be True or False; got {value!r}")
    return bool(value)


def _positive(value, what: str, unit: str = "m", zero_ok: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
        raise ArmtwinError(f"{what} must be a {'non-negative' if zero_ok else 'positive'} number ({unit}); got {value!r}")
    return v


class TableEnv(gym.Env):
    """Base of :class:`ReachEnv` and :class:`PickPlaceEnv` (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    _OPTION_KEYS: tuple[str, ...] = ("start",)
    twin: Twin
    grid: Grid
    #: set by the subclass: target tolerance (m), the ``shaping`` keyword, default start state
    tolerance: float
    _shaping_arg: float | None
    start: int | None
    _tcp_cloud: np.ndarray          # (S, 3) TCP of every grid state (m)

    # ------------------------------------------------------------------ construction
    def _configure(self, robot, scene, bins, *, observation, reward, rewards, gamma, distance, render_mode,
                   width, height, solvable=False, exact=False):
        """Validate the common keywords, then build the twin and the grid (the only PyBullet part)."""
        self.solvable = _flag(solvable, "solvable")
        self.exact = _flag(exact, "exact")
        self._exact_q: np.ndarray | None = None
        if observation not in OBSERVATIONS:
            raise ArmtwinError(f"observation must be one of {', '.join(map(repr, OBSERVATIONS))}; got {observation!r}")
        if reward not in REWARD_MODES:
            raise ArmtwinError(f"reward must be one of {', '.join(map(repr, REWARD_MODES))}; got {reward!r}")
        if distance not in DISTANCES:
            raise ArmtwinError(f"distance must be one of {', '.join(map(repr, DISTANCES))}; got {distance!r}")
        if render_mode not in (None, "rgb_array"):
            raise ArmtwinError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
        try:
            rewards = tuple(float(r) for r in rewards)
        except (TypeError, ValueError):
            rewards = ()
        if len(rewards) != 3 or not all(map(math.isfinite, rewards)):
            raise ArmtwinError(f"rewards must be three finite numbers (success, failure, neutral); got {rewards!r}")
        try:
            gamma = float(gamma)
        except (TypeError, ValueError):
            gamma = math.nan
        if not 0.0 < gamma < 1.0:
            raise ArmtwinError(f"gamma must be in (0, 1); got {gamma}")
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 16 <= v <= 4096:
                raise ArmtwinError(f"{name} must be a whole number of pixels in 16..4096; got {v!r}")
        self.observation, self.reward_mode, self.rewards, self.gamma = observation, reward, rewards, gamma
        self.distance = distance
        self.render_mode, self.width, self.height = render_mode, int(width), int(height)
        self._s: int | None = None
        self._P = None
        self._trail: list[np.ndarray] = []
        self._trail_epoch = 0
        self._drawn = {"targets": None, "target_ids": [], "trail_epoch": -1, "trail_ids": []}
        self._camera = None

        from armtwin.twin import Twin

        ps = robot if isinstance(robot, (ParameterSet, UrdfRobot)) else load_robot(robot)
        self.twin = Twin(ps, scene)
        #: the robot family's name (its task defaults), None for a URDF robot
        self.family: str | None = ps.family.name if isinstance(ps, ParameterSet) else None
        self.grid = Grid.for_robot(ps, bins)
        #: ``Discrete(2 nq)``: action ``2 j + k`` moves joint ``j`` one bin down (k = 0) or up
        self.action_space = spaces.Discrete(self.grid.n_actions)

    def _install(self, next_state, outcome, sparse_reward, tcp, target_distance, start_mask, unreachable: str):
        """Check that some default start reaches a success without a collision, then derive the
        reward table of the reward mode. ``tcp`` (n, 3) is the TCP of every environment state,
        ``target_distance`` (n,) its straight distance to go (m). Nothing changes on a failed check."""
        ns = np.ascontiguousarray(next_state, dtype=np.int32)
        oc = np.ascontiguousarray(outcome, dtype=np.int8)
        start_mask = np.asarray(start_mask, dtype=bool)
        if not start_mask.any():
            raise ArmtwinError(f"{unreachable}: every free state is inside the target region; "
                               "expected free states to start from (move the target or lower tolerance)")
        value = shortest_path(ns, oc).value
        solvable = start_mask & (value > 0)
        if not solvable.any():
            raise ArmtwinError(f"{unreachable}: no collision-free start state reaches it without a collision "
                               "(move the target, or raise tolerance or bins)")
        terminal = oc != NEUTRAL
        R = np.asarray(sparse_reward, dtype=np.float64).copy()
        potential, shaping = None, self._shaping_arg
        if self.reward_mode == "dense":
            d = route_distance(ns, oc, tcp) if self.distance == "route" else np.asarray(target_distance, float)
            if shaping is None:     # 0 <= Phi <= success: no collision pays, no stay pays
                shaping = (abs(self.rewards[0]) or 1.0) / max(float(d.max()), 1e-9)
            potential = self.rewards[0] - shaping * d
            R += self.gamma * np.where(terminal, 0.0, potential[ns]) - potential[:, None]
        self._ns, self._oc, self._terminal, self._R = ns, oc, terminal, R
        self._start_mask, self.potential, self.shaping, self._P = start_mask, potential, shaping, None
        self._solvable_mask = solvable

    def _make_observation_space(self, layout: tuple[str, ...]):
        """The space of the observation mode; ``layout`` names the "joints" entries after the
        robot's normalised joints: ``"m"`` a point (3 values, m), ``"phase"`` one value in [0, 1]."""
        n = self.n_states
        if self.observation == "index":
            return spaces.Discrete(n)
        if self.observation == "onehot":
            return spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)
        # metres: the TCP cloud of the grid, widened by the target tolerance (every accepted
        # target lies within tolerance of a free state's TCP)
        margin = self.tolerance + 1e-3
        lo_m, hi_m = self._tcp_cloud.min(axis=0) - margin, self._tcp_cloud.max(axis=0) + margin
        parts = {"m": (lo_m, hi_m), "phase": (np.zeros(1), np.ones(1))}
        nq = self.grid.n_joints
        lo = np.concatenate([-np.ones(nq)] + [parts[k][0] for k in layout])
        hi = np.concatenate([np.ones(nq)] + [parts[k][1] for k in layout])
        return spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)

    # ------------------------------------------------------------------ the model
    @property
    def n_states(self) -> int:
        """Number of environment states (the rows of ``P``)."""
        return int(self._ns.shape[0])

    @property
    def start_states(self) -> np.ndarray:
        """``(n,)`` bool: the states a reset draws its start from by default (collision-free,
        outside the target region)."""
        return self._start_mask.copy()

    @property
    def solvable_starts(self) -> np.ndarray:
        """``(n,)`` bool: the :attr:`start_states` from which the target can be reached without a
        collision (what ``solvable=True`` draws from; the rest are walled in by obstacles or
        collisions on every route)."""
        return self._solvable_mask.copy()

    @property
    def state(self) -> int | None:
        """The current environment state (an index into ``P``), None before the first reset."""
        return self._s

    @property
    def P(self) -> dict[int, dict[int, list[tuple[float, int, float, bool]]]]:
        """toy_text transitions over environment states, in every observation mode:
        ``P[s][a] == [(1.0, next_s, reward, terminated)]`` with this env's reward mode."""
        if self._P is None:
            ns, R, T = self._ns.tolist(), self._R.tolist(), self._terminal.tolist()
            A = self.grid.n_actions
            self._P = {s: {a: [(1.0, ns[s][a], R[s][a], T[s][a])] for a in range(A)}
                       for s in range(len(ns))}
        return self._P

    def transition_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(next_state, outcome)``, both ``(n, 2 nq)``: the planners' input (armtwin.rl.planners)."""
        return self._ns, self._oc

    def reward_array(self) -> np.ndarray:
        """``(n, 2 nq)`` float64: the reward of every transition in this env's reward mode."""
        return self._R

    def observe(self, state: Any) -> Any:
        """The observation of environment state ``state`` in this env's observation mode."""
        s = int(state)
        if self.observation == "index":
            return s
        if self.observation == "onehot":
            obs = np.zeros(self.n_states, dtype=np.float32)
            obs[s] = 1.0
            return obs
        return self._features(s)

    def _q_normalised(self, grid_state: int) -> np.ndarray:
        g = self.grid
        return np.clip(2.0 * (g.q(grid_state) - g.lower) / (g.upper - g.lower) - 1.0, -1.0, 1.0)

    def _parse_start(self, value) -> int:
        """A start given as an environment state (int) or joint values (one per joint, nearest grid state)."""
        arr = np.asarray(value)
        if arr.ndim == 0 and arr.dtype.kind in "iu":
            s = int(arr)
            if not 0 <= s < self.n_states:
                raise ArmtwinError(f"start state {s} is outside 0..{self.n_states - 1}")
            where = f"start state {s} (joints {np.round(self.grid.q(s % self.grid.n_states), 4).tolist()})"
        elif arr.ndim == 1:
            q = self.twin.params.check_q(value, what="start")
            s = int(self.grid.nearest(q))
            where = f"start {np.round(q, 4).tolist()} (nearest grid state {np.round(self.grid.q(s), 4).tolist()})"
        else:
            raise ArmtwinError(f"start must be a state index (int) or joint values ({self.grid.n_joints} numbers); "
                               f"got {value!r}")
        if self._collides(s):
            raise ArmtwinError(f"{where} collides; expected a collision-free start")
        return s

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise ArmtwinError(f"reset options must be a dict; got {type(options).__name__}")
        opts = dict(options or {})
        keys = (*self._OPTION_KEYS, "solvable")
        unknown = sorted(set(opts) - set(keys))
        if unknown:
            raise ArmtwinError(f"unknown reset option {unknown[0]!r}; expected {', '.join(keys)}")
        solvable = self.solvable if opts.get("solvable") is None else _flag(opts["solvable"], "reset option solvable")
        self._apply_targets(opts)
        if opts.get("start") is not None:
            s = self._parse_start(opts["start"])
        elif self.start is not None:
            s = self.start
        else:
            candidates = np.flatnonzero(self._solvable_mask if solvable else self._start_mask)
            s = int(candidates[self.np_random.integers(candidates.size)])
        self._s = s
        self._exact_q = None
        self._trail_epoch += 1
        self._trail = [self._tcp(s)] if self.render_mode else []
        return self.observe(s), self._info()

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._s is None:
            raise ArmtwinError("step() before reset(); call reset() first")
        if not self.action_space.contains(action):
            raise ArmtwinError(f"action must be 0..{self.grid.n_actions - 1}; got {action!r}")
        s, a = self._s, int(action)
        self._s = s2 = int(self._ns[s, a])
        terminated = bool(self._terminal[s, a])
        if self.render_mode and len(self._trail) < MAX_TRAIL:
            tcp = self._tcp(s2)
            if not self._trail or not np.array_equal(tcp, self._trail[-1]):
                self._trail.append(tcp)
        info = self._info()
        info["is_success"] = bool(self._oc[s, a] == SUCCESS)
        exact = self._exact_step(s, a, s2)
        self._exact_q = exact.get("exact_q")
        info.update(exact)
        return self.observe(s2), float(self._R[s, a]), terminated, False, info

    def _info(self) -> dict:
        s = self._s
        assert s is not None
        g = s % self.grid.n_states
        return {"state": s, "q": self.grid.q(g), "tcp": self._tcp(s), **self._info_extra(s)}

    def _info_extra(self, s) -> dict:
        return {}

    # ------------------------------------------------------------------ pictures
    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._s is None:
            raise ArmtwinError("render() before reset(); call reset() first")
        self._sync_markers()
        held = self._held_radius_at(self._s)
        if held is not None:
            self.twin.set_held(held)
        try:
            q = self.grid.q(self._s % self.grid.n_states) if self._exact_q is None else self._exact_q
            return self.twin.render(q, width=self.width, height=self.height, camera=self.camera)
        finally:
            if held is not None:
                self.twin.set_held(None)

    @property
    def camera(self) -> dict:
        """The render camera (``twin.render(camera=...)``): a fixed three-quarter view fitted so
        that the robot's base and every TCP the grid can reach are in the picture."""
        if self._camera is None:
            pts = np.vstack([self._tcp_cloud.astype(np.float64), np.zeros((1, 3))])
            self._camera = fit_camera(pts, self.width, self.height)
        return self._camera

    def _pixel(self) -> float:
        """The size (m) of one pixel at the camera's target."""
        return 2.0 * self.camera["distance"] * math.tan(math.radians(FOV_DEG / 2)) / self.height

    def _sync_markers(self):
        twin, d, px = self.twin, self._drawn, self._pixel()
        want = tuple((tuple(float(v) for v in xyz), max(0.5 * self.tolerance, 2.5 * px), rgba)
                     for xyz, rgba in self._target_markers())
        if want != d["targets"]:
            for m in d["target_ids"]:
                twin.remove_marker(m)
            d["target_ids"] = [twin.add_marker(xyz, radius=r, rgba=rgba) for xyz, r, rgba in want]
            d["targets"] = want
        if d["trail_epoch"] != self._trail_epoch:
            for m in d["trail_ids"]:
                twin.remove_marker(m)
            d["trail_ids"], d["trail_epoch"] = [], self._trail_epoch
        r_trail = max(0.15 * self.tolerance, 1.2 * px)
        for xyz in self._trail[len(d["trail_ids"]):]:
            d["trail_ids"].append(twin.add_marker(xyz, radius=r_trail, rgba=_TRAIL_RGBA))

    def _held_radius_at(self, s) -> float | None:
        return None

    def _exact_step(self, s: int, a: int, s2: int) -> dict:
        """The exact final step's ``info`` entries of the transition ``s -a-> s2`` (:mod:`.exact`)."""
        return {}

    def close(self) -> None:
        twin = getattr(self, "twin", None)
        if twin is not None:
            twin.close()         # idempotent

    # ------------------------------------------------------------------ subclass hooks
    def _apply_targets(self, options: dict) -> None:
        raise NotImplementedError

    def _collides(self, s: int) -> bool:
        raise NotImplementedError

    def _tcp(self, s: int) -> np.ndarray:
        raise NotImplementedError

    def _features(self, s: int) -> np.ndarray:
        raise NotImplementedError

    def _target_markers(self) -> list:
        raise NotImplementedError


def sparse_rewards(outcome: ArrayLike, rewards: Sequence[float]) -> np.ndarray:
    """``(n, A)`` float64: success, failure or neutral reward per outcome."""
    rs, rf, rn = rewards
    return np.where(outcome == SUCCESS, rs, np.where(outcome == FAILURE, rf, rn)).astype(np.float64)
