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
from armtwin.text import shown
from armtwin.rl.paths import ENTRY_RADIUS, entry_state, neighbour_states
from armtwin.rl.planners import FAILURE, NEUTRAL, SUCCESS, rollout

if TYPE_CHECKING:
    from armtwin.rl.path_io import PathPlanFile
    from armtwin.rl.policy_io import PolicyFile
    from armtwin.twin.scene import Scene
    from armtwin.urdf import Robot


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
    """Joint states (n, nq) visited while following the policy from several collision-free
    start states (seeded)."""
    grid = pf.grid
    rng = np.random.default_rng(seed)
    paths = policy_paths(pf, n_starts=n_starts, max_steps=max_steps, rng=rng)
    visited = np.concatenate(paths) if paths else np.zeros(0, dtype=np.int64)
    states = np.unique(visited) if len(visited) else np.flatnonzero(~np.asarray(pf.collides, dtype=bool))
    pick = rng.choice(len(states), size=min(n_samples, len(states)), replace=False)
    return np.asarray(grid.q(states[np.sort(pick)]), dtype=float).reshape(-1, grid.n_joints)


@dataclass(frozen=True)
class PathFile:
    """A joint path to execute: ``path_q`` (N, nq) and what the file says about it; a task file
    from ``armtwin pick-place -o`` adds the gripper events ``(index into path_q, "close" |
    "open")``, the held object's radius and the pick and place points."""

    path_q: np.ndarray
    robot: "str | Robot | None"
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


#: the entries a path or task file may hold (a task file nothing else), and what they inflate to at most
PATH_ENTRIES = ("path_q", "robot", "format", "ps_toml", "scene", "scene_hash", "scene_toml", "gripper_index",
                "gripper_action", "held_radius", "pick", "place", "joint_names", "checksum")
#: the most joints a path file's states may have (a robot model has at most as many)
MAX_PATH_JOINTS = 64
MAX_PATH_FILE_BYTES = 64 << 20
PATH_MADE_BY = ("a policy file from 'armtwin train', a task file from 'armtwin pick-place -o' or an .npz with a "
                "joint path 'path_q' (N, joints)")


def load_path(path: str, start=None) -> PathFile:
    """The joint path stored in ``path``: a policy file from ``armtwin train`` (rolled out from
    ``start``, default the robot's home), a path file of its lattice search, or an ``.npz`` with a
    joint path ``path_q`` (N, nq) and optionally the ``robot`` (a task file also stores the robot's
    ``joint_names``). The archive's
    directory is read first: a task file (it names its ``format``) holds only its own entries, of
    at most :data:`MAX_PATH_FILE_BYTES`, with the checksum over them; a plain path file's other
    entries are never read."""
    from armtwin.io import NpzArchive
    from armtwin.rl.path_io import is_path_file, load_path_file
    from armtwin.workflows.pick_place import OLD_TASK_FORMATS

    if is_path_file(path):                  # a lattice plan from 'armtwin train': checked as a policy file is
        pf = load_path_file(path)
        return PathFile(pf.path_q, pf.ps, pf.scene(), pf.goal, lattice=pf)

    data: dict = {}
    with NpzArchive(path, "path file", PATH_MADE_BY) as z:
        names = z.names
        if "path_q" in names:
            known = [n for n in names if n in PATH_ENTRIES]
            if "format" in names:
                z.check_entries(PATH_ENTRIES)
            if z.inflated(known) > MAX_PATH_FILE_BYTES:
                raise ArmtwinError(f"{path}: its entries inflate to {z.inflated(known):,} bytes; a path file holds "
                                   f"at most {MAX_PATH_FILE_BYTES:,}: refusing to inflate it")
            data = {n: z.read(n) for n in known}
            fmt = _entry_text(path, data, "format") if "format" in data else None
            if fmt in OLD_TASK_FORMATS:
                raise ArmtwinError(f"{path}: a task file of the older format {fmt} (no checksum over its arrays); "
                                   "expected a task file of the current format: plan it again with "
                                   "'armtwin pick-place ... -o'")
            z.verify(data, required=fmt is not None)
    if "path_q" in names:
        path_q = data["path_q"]
        if path_q.dtype.kind not in "iuf" or path_q.ndim != 2 or not 1 <= path_q.shape[1] <= MAX_PATH_JOINTS \
                or len(path_q) == 0 or not np.all(np.isfinite(path_q)):
            raise ArmtwinError(f"{path}: path_q must be finite joint states of shape (N, joints); got {path_q.dtype} "
                               f"of shape {path_q.shape}")
        robot = _entry_text(path, data, "robot") if "robot" in data else None
        extra = {k: v for k, v in data.items() if k not in ("path_q", "robot", "checksum")}
        return _task_file(path, path_q.astype(float), robot, extra)
    if "policy" not in names:
        raise ArmtwinError(f"{path} has neither a policy nor a 'path_q' array; expected a policy file from "
                           f"'armtwin train' or a planned joint path (N, joints) (found {', '.join(names) or 'nothing'})")
    from armtwin.rl.policy_io import load_policy

    pf = load_policy(path)
    ps = pf.ps
    q0 = ps.home if start is None else ps.check_q(start, "--start")
    run = rollout_from(pf, q0)
    return PathFile(run.path_q, ps, pf.scene(), np.asarray(pf.goal, dtype=float), policy=pf)


def _entry_text(path, data, name) -> str:
    a = data[name]
    if a.dtype.kind != "U" or a.shape != ():
        raise ArmtwinError(f"{path}: {name} holds {a.dtype} of shape {a.shape}; expected text")
    return str(a)


def _entry(path, data, name, kinds: str, shape: tuple | None = None, ndim: int | None = None) -> np.ndarray:
    a = data[name]
    if a.dtype.kind not in kinds or (shape is not None and a.shape != shape) or (ndim is not None and a.ndim != ndim):
        want = {"iu": "whole numbers", "f": "numbers", "fiu": "numbers", "U": "text"}.get(kinds, kinds)
        form = f" of shape {shape}" if shape is not None else f" in {ndim} dimension(s)" if ndim is not None else ""
        raise ArmtwinError(f"{path}: {name} holds {a.dtype} of shape {a.shape}; expected {want}{form}")
    return a


def _task_file(path, path_q, robot, extra) -> PathFile:
    """A joint path file, with what a task file from ``armtwin pick-place -o`` adds."""
    from armtwin.values import MAX_DISTANCE_M, vec3

    from armtwin.workflows.pick_place import TASK_FORMATS

    ps = robot
    fmt = _entry_text(path, extra, "format") if "format" in extra else None
    if fmt is not None and fmt not in TASK_FORMATS:
        raise ArmtwinError(f"{path}: task file format {fmt[:40]!r}; expected one of {', '.join(TASK_FORMATS)} "
                           "(written by 'armtwin pick-place -o')")
    for name in ("ps_toml", "scene", "scene_hash", "scene_toml"):
        if name in extra:
            _entry_text(path, extra, name)
    if "ps_toml" in extra:
        from armtwin.urdf.params import parse_robot_toml

        ps = parse_robot_toml(str(extra["ps_toml"]), f"{path} (robot)")
        names = [str(n) for n in _entry(path, extra, "joint_names", "U", ndim=1)] if "joint_names" in extra \
            else list(ps.joint_names)
        if names != list(ps.joint_names) or path_q.shape[1] != ps.nq:
            raise ArmtwinError(f"{path}: path_q has {path_q.shape[1]} joints named {shown(', '.join(names)[:200])}; "
                               f"the stored robot {shown(ps.name)} has {shown(', '.join(ps.joint_names))}; the file "
                               "is damaged")
    scene = _stored_scene(path, extra)
    index = _entry(path, extra, "gripper_index", "iu", ndim=1) if "gripper_index" in extra else np.zeros(0, np.int64)
    action = _entry(path, extra, "gripper_action", "U", ndim=1) if "gripper_action" in extra else np.zeros(0, str)
    index, action = index.astype(np.int64), [str(a) for a in action]
    if len(index) != len(action) or any(a not in ("close", "open") for a in action) or \
            np.any((index < 0) | (index >= len(path_q))):
        raise ArmtwinError(f"{path}: gripper events must pair indices into path_q with 'close' or 'open'; got "
                           f"{index.tolist()[:10]} and {[a[:10] for a in action[:10]]}")
    held = float(_entry(path, extra, "held_radius", "fiu", shape=())) if "held_radius" in extra else None
    if held is not None and not (np.isfinite(held) and 0 < held <= 1.0):
        raise ArmtwinError(f"{path}: held_radius must be > 0 m and at most 1 m; got {held}")
    pick = vec3(_entry(path, extra, "pick", "fiu", shape=(3,)), f"{path}: pick", limit=MAX_DISTANCE_M) \
        if "pick" in extra else None
    place = vec3(_entry(path, extra, "place", "fiu", shape=(3,)), f"{path}: place", limit=MAX_DISTANCE_M) \
        if "place" in extra else None
    return PathFile(path_q, ps, scene, place, tuple(zip(index.tolist(), action)), held, pick, place)


def _stored_scene(path, extra: dict):
    """The scene a path file carries: as data with its hash (mesh files by absolute path and
    checksum, checked), or as the TOML text older task files held (without mesh obstacles: their
    relative paths would resolve against the folder ``execute`` runs in); None without one."""
    if "scene" in extra:
        from armtwin.io import parse_json
        from armtwin.rl.policy_io import scene_from_data

        try:
            data = parse_json(str(extra["scene"]), "scene")
        except ArmtwinError:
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
    from armtwin.twin import parse_scene

    from armtwin.io import parse_toml

    try:
        raw = parse_toml(text, f"{path} (scene)").get("obstacle", [])
    except ArmtwinError:
        raw = []                            # parse_scene names the error
    if isinstance(raw, list) and any(isinstance(o, dict) and o.get("shape") == "mesh" for o in raw):
        raise ArmtwinError(f"{path}: an older task file whose scene has mesh obstacles (their files are not "
                           "pinned); expected a task file of the current format: plan it again with "
                           "'armtwin pick-place ... -o'")
    return parse_scene(text, f"{path} (scene)")
