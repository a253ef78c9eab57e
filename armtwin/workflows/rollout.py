"""Rolling a trained policy out from a joint state, and the files that carry paths.

One routine (:func:`rollout_from`) serves every command that follows a policy from a joint
state — ``run`` in the twin, ``execute`` on an arm, the live view's plan preview — and
:func:`sample_policy_poses` samples the poses the explanation derives lengths from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.rl.paths import ENTRY_RADIUS, entry_state, neighbour_states
from armtwin.rl.planners import FAILURE, NEUTRAL, SUCCESS, rollout

if TYPE_CHECKING:
    from armtwin.rl.path_io import PathPlanFile
    from armtwin.rl.policy_io import PolicyFile
    from armtwin.twin.scene import Scene
    from armtwin.urdf import ParameterSet


@dataclass(frozen=True)
class Rollout:
    """A policy followed from ``start_q``: the grid ``states`` visited (the entry state first),
    ``path_q`` (``start_q`` then the joint states of ``states``), and the outcome of the last
    transition (``SUCCESS``, ``FAILURE`` or ``NEUTRAL`` when it stopped on a loop or the step
    limit). ``exact_q``: the IK branch at the goal that a policy with an exact final approach
    ends on (the last row of ``path_q``), None when the path ends on the grid."""

    start_q: np.ndarray
    states: np.ndarray
    path_q: np.ndarray
    last_outcome: int
    exact_q: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.states) - 1

    @property
    def succeeded(self) -> bool:
        return self.last_outcome == SUCCESS

    @property
    def failed(self) -> bool:
        return self.last_outcome == FAILURE


def default_max_steps(grid) -> int:
    """A generous step limit: four sweeps along every joint."""
    return 4 * int(np.sum(grid.bins)) + 10


def rollout_from(pf, start_q, *, max_steps: int | None = None, segment_collides=None) -> Rollout:
    """Follow the policy of ``pf`` (a :class:`~armtwin.rl.policy_io.PolicyFile`) from joint state
    ``start_q``: join the grid at the nearest free state within a few grid steps reachable on a
    proven-free straight segment from which the goal can be reached, if any
    (:func:`armtwin.rl.paths.entry_state`; ``segment_collides(q_a, q_b)`` from the twin), then
    follow the policy until a success, a failure, a loop or ``max_steps``. A policy with an exact
    final approach (``pf.approach``) then ends on the IK branch its last state joins, the straight
    segment proven again by ``segment_collides`` when given (not proven: the path ends on the grid)."""
    q0 = np.asarray(start_q, dtype=float)
    grid = pf.grid
    # join a neighbour from which the policy reaches the goal, if there is one
    reach = (np.asarray(pf.value) > 0) | np.asarray(pf.goal_mask, dtype=bool)
    near = neighbour_states(grid, q0, ENTRY_RADIUS)
    near = near[~np.asarray(pf.collides, dtype=bool)[near]]
    s0 = entry_state(pf, q0, segment_collides, reachable=reach if reach[near].any() else None)
    steps = default_max_steps(grid) if max_steps is None else int(max_steps)
    approach = getattr(pf, "approach", None)
    if approach is not None and approach.mask[s0]:      # on the goal region already: the exact segment next
        states = np.array([s0], dtype=np.int64)
    else:
        states = rollout(pf.policy, pf.next_state, pf.outcome, s0, steps)
    last = int(pf.outcome[states[-2], pf.policy[states[-2]]]) if len(states) > 1 else NEUTRAL
    path_q = np.vstack([q0[None], grid.q(states)])
    end = int(states[-1])
    if approach is not None and (last == SUCCESS or len(states) == 1) and approach.mask[end]:
        q_exact = approach.q_exact(end)
        if segment_collides is None or not segment_collides(path_q[-1], q_exact):
            return Rollout(q0, states, np.vstack([path_q, q_exact]), SUCCESS, q_exact)
    return Rollout(q0, states, path_q, last)


def policy_paths(pf, *, seed: int = 0, n_starts: int = 8, max_steps: int | None = None, rng=None) -> list:
    """The grid-state paths (arrays of states) the policy follows from up to ``n_starts``
    collision-free start states (seeded; ``rng`` continues a generator instead), without the
    colliding states a failing path ends in."""
    grid = pf.grid
    free = np.flatnonzero(~np.asarray(pf.collides, dtype=bool))
    if free.size == 0:
        raise ArmtwinError("every grid state of the policy collides; expected a scene that leaves room for the arm")
    rng = np.random.default_rng(seed) if rng is None else rng
    steps = default_max_steps(grid) if max_steps is None else int(max_steps)
    starts = rng.choice(free, size=min(free.size, max(n_starts, 1) * 4), replace=False)
    paths = []
    for s in starts:
        path = rollout(pf.policy, pf.next_state, pf.outcome, int(s), steps)
        if len(path) < 2:
            continue
        # a failing last move ends in a colliding state: keep only the free ones
        paths.append(np.asarray([int(x) for x in path if not pf.collides[x]], dtype=np.int64))
        if len(paths) >= n_starts:
            break
    return paths


def sample_policy_poses(pf, n_samples: int, *, seed: int = 0, n_starts: int = 8, max_steps: int | None = None):
    """Joint states (n, 3) visited while following the policy from several collision-free
    start states (seeded)."""
    grid = pf.grid
    rng = np.random.default_rng(seed)
    paths = policy_paths(pf, n_starts=n_starts, max_steps=max_steps, rng=rng)
    visited = np.concatenate(paths) if paths else np.zeros(0, dtype=np.int64)
    states = np.unique(visited) if len(visited) else np.flatnonzero(~np.asarray(pf.collides, dtype=bool))
    pick = rng.choice(len(states), size=min(n_samples, len(states)), replace=False)
    return np.asarray(grid.q(states[np.sort(pick)]), dtype=float).reshape(-1, 3)


@dataclass(frozen=True)
class PathFile:
    """A joint path to execute: ``path_q`` (N, 3) and what the file says about it; a task file
    from ``armtwin pick-place -o`` adds the gripper events ``(index into path_q, "close" |
    "open")``, the held object's radius and the pick and place points."""

    path_q: np.ndarray
    robot: "str | ParameterSet | None"
    scene: "Scene | None"
    goal: np.ndarray | None
    gripper: tuple[tuple[int, str], ...] = ()
    held_radius: float | None = None
    pick: np.ndarray | None = None
    place: np.ndarray | None = None
    #: a policy file's policy (``path_q`` is its rollout from the start asked for): an arm rolls
    #: it out again from where it stands (:func:`rollout_from`)
    policy: "PolicyFile | None" = None
    #: a path file's plan (:class:`armtwin.rl.path_io.PathPlanFile`): an arm joins it on its lattice
    #: (:func:`armtwin.workflows.plan_any.join_path`)
    lattice: "PathPlanFile | None" = None


def load_path(path: str, start=None) -> PathFile:
    """The joint path stored in ``path``: a policy file from ``armtwin train`` (rolled out from
    ``start``, default the robot's home), a path file of its lattice search, or an ``.npz`` with a
    joint path ``path_q`` (N, 3) and optionally the ``robot``."""
    import os

    if not os.path.isfile(path):
        raise ArmtwinError(f"policy file {path} not found")
    from armtwin.rl.path_io import is_path_file, load_path_file

    if is_path_file(path):                  # a lattice plan from 'armtwin train': checked as a policy file is
        pf = load_path_file(path)
        return PathFile(pf.path_q, pf.ps, pf.scene(), pf.goal, lattice=pf)
    try:
        with np.load(path, allow_pickle=False) as data:
            files = list(data.files)
            path_q = np.asarray(data["path_q"], dtype=float) if "path_q" in files else None
            robot = str(data["robot"]) if "robot" in files else None
            extra = {k: data[k] for k in ("format", "ps_toml", "scene", "scene_hash", "scene_toml", "gripper_index",
                                          "gripper_action", "held_radius", "pick", "place") if k in files}
    except (OSError, ValueError, EOFError) as exc:
        raise ArmtwinError(f"cannot read {path} as an .npz file ({type(exc).__name__}); expected a policy "
                           "file from 'armtwin train' or a joint path") from None
    if path_q is not None:
        if path_q.ndim != 2 or path_q.shape[1] != 3 or len(path_q) == 0 or not np.all(np.isfinite(path_q)):
            raise ArmtwinError(f"{path}: path_q must be finite joint states of shape (N, 3); got shape {path_q.shape}")
        return _task_file(path, path_q, robot, extra)
    if "policy" not in files:
        raise ArmtwinError(f"{path} has neither a policy nor a 'path_q' array; expected a policy file from "
                           f"'armtwin train' or a planned joint path (N, 3) (found {', '.join(files) or 'nothing'})")
    from armtwin.rl.policy_io import load_policy

    pf = load_policy(path)
    ps = pf.ps
    q0 = ps.home if start is None else ps.check_q(start, "--start")
    run = rollout_from(pf, q0)
    return PathFile(run.path_q, ps, pf.scene(), np.asarray(pf.goal, dtype=float), policy=pf)


def _task_file(path, path_q, robot, extra) -> PathFile:
    """A joint path file, with what a task file from ``armtwin pick-place -o`` adds."""
    from armtwin.values import vec3

    from armtwin.workflows.pick_place import TASK_FORMATS

    ps = robot
    fmt = str(extra["format"]) if "format" in extra else None
    if fmt is not None and fmt not in TASK_FORMATS:
        raise ArmtwinError(f"{path}: task file format {fmt!r}; expected one of {', '.join(TASK_FORMATS)} "
                           "(written by 'armtwin pick-place -o')")
    if "ps_toml" in extra:
        from armtwin.urdf.params import parse_robot_toml

        ps = parse_robot_toml(str(extra["ps_toml"]), f"{path} (robot)")
    scene = _stored_scene(path, extra)
    index = np.asarray(extra.get("gripper_index", np.zeros(0)), dtype=np.int64).reshape(-1)
    action = [str(a) for a in np.asarray(extra.get("gripper_action", np.zeros(0, dtype=str))).reshape(-1)]
    if len(index) != len(action) or any(a not in ("close", "open") for a in action) or \
            np.any((index < 0) | (index >= len(path_q))):
        raise ArmtwinError(f"{path}: gripper events must pair indices into path_q with 'close' or 'open'; got "
                           f"{index.tolist()} and {action}")
    held = float(extra["held_radius"]) if "held_radius" in extra else None
    if held is not None and not (np.isfinite(held) and held > 0):
        raise ArmtwinError(f"{path}: held_radius must be > 0 m; got {held}")
    pick = vec3(extra["pick"], f"{path}: pick") if "pick" in extra else None
    place = vec3(extra["place"], f"{path}: place") if "place" in extra else None
    return PathFile(path_q, ps, scene, place, tuple(zip(index.tolist(), action)), held, pick, place)


def _stored_scene(path, extra: dict):
    """The scene a path file carries: as data with its hash (mesh files by absolute path and
    checksum, checked), or as the TOML text older task files held (without mesh obstacles: their
    relative paths would resolve against the folder ``execute`` runs in); None without one."""
    import json

    if "scene" in extra:
        from armtwin.rl.policy_io import scene_from_data

        try:
            data = json.loads(str(extra["scene"]))
        except ValueError:
            data = None
        if not isinstance(data, dict) or "scene_hash" not in extra:
            raise ArmtwinError(f"{path}: the task file's scene is damaged; expected the scene data and scene_hash "
                               "'armtwin pick-place -o' writes")
        try:
            return scene_from_data(data, str(extra["scene_hash"]), holder="task")
        except ArmtwinError as exc:
            raise ArmtwinError(f"{path}: {exc}") from None
    text = str(extra.get("scene_toml", ""))
    if not text:
        return None
    import tomllib

    from armtwin.twin import parse_scene

    try:
        raw = tomllib.loads(text).get("obstacle", [])
    except tomllib.TOMLDecodeError:
        raw = []                            # parse_scene names the error
    if isinstance(raw, list) and any(isinstance(o, dict) and o.get("shape") == "mesh" for o in raw):
        raise ArmtwinError(f"{path}: an older task file whose scene has mesh obstacles (their files are not "
                           "pinned); expected a task file of the current format: plan it again with "
                           "'armtwin pick-place ... -o'")
    return parse_scene(text, f"{path} (scene)")
