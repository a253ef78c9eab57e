"""Policy files (.npz): everything needed to check a trained policy offline, in a few MB.

Format ``armtwin-policy-3`` (compressed npz; every entry is validated on load; the archive's
directory, entry names and sizes are checked before anything is inflated):

- ``meta``: a JSON object: format, robot, its ``joint_names`` (base to tip; files written before
  they were stored have three joints and load as before), URDF and scene hashes, planner, gamma,
  rewards, tolerance, iterations;
- ``ps_toml``: the robot's TOML text (a parameter set, or a URDF robot naming its URDF by
  absolute path: the URDF hash must still match); ``scene``: the scene as JSON data (obstacles
  with mesh paths resolved against their scene file, so it loads from any folder);
- the grid (``lower``, ``upper``, ``bins``: one value per joint) and ``goal`` (x, y, z);
- the table: ``collides`` and the motion proof ``motion_up`` as packed bits; next states, the
  six motion verdicts and TCPs are derived on load (:mod:`armtwin.rl.derive`). A table that is
  not its grid's own stores ``next_state``, ``motion_collides`` (bits) and ``tcp`` instead;
- ``goal_states``: the goal region's states; the outcomes are derived from it and the table
  (a file whose outcomes do not follow from them stores ``outcome``);
- the planner's ``policy`` (int8) and ``value``: its distinct levels (``value_levels``) and a
  code per state (``value_code``), or ``value`` itself when it has too many levels;
- trained with ``--samples K``: ``collision_probability`` (S,) and ``motion_collision_probability``
  (S, 2n), float32 in 0..1 (:mod:`armtwin.rl.uncertainty`), and in ``meta`` the ``samples``, their
  ``seed`` and the ``robust`` threshold the plan treated as failure above. The table stays the
  nominal twin's; the robust plan's outcomes are stored;
- the exact final approach (:mod:`armtwin.rl.approach`): ``approach_q`` (K, n), the goal's
  free IK branches, and ``approach_branch`` (one per goal state), the branch each goal state
  joins on a proven-free straight segment; the branches' TCPs must lie within the IK tolerance
  of ``goal`` (checked on load with the stored robot's model). Files without them end on the grid;
- ``checksum``: sha256 over all the other arrays (:func:`armtwin.io.arrays_checksum`): a flipped
  bit, a truncated or re-saved entry is refused. It is not a signature: whoever edits a file on
  purpose can compute it again; then only the semantic checks stand (hashes of the parameter set
  and the scene, outcomes that follow from the table, ranges and shapes), and a ``collides`` entry
  edited consistently to call a colliding state free is not caught on load — ``execute``'s
  safety twin still checks every command on the arm.

Files of the older formats ``armtwin-policy-1`` and ``-2`` (no checksum) are refused with a
message to retrain.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import hashlib
import json
from functools import cached_property, partial
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError
from armtwin.io import CHECKSUM_ENTRY, NpzArchive, atomic_write, npz_bytes, parse_json
from armtwin.urdf.params import parse_robot_toml

from .derive import grid_tcp, pack, unpack
from .grid import Grid
from .planners import FAILURE, NEUTRAL, PLANNERS, SUCCESS
from .transitions import Table, outcomes

if TYPE_CHECKING:
    from armtwin.twin import Scene
    from armtwin.urdf import Robot

FORMAT = "armtwin-policy-3"
OLD_FORMATS = ("armtwin-policy-1", "armtwin-policy-2")
#: bytes a policy file's entries may inflate to per grid state and joint (the largest: next
#: states, TCPs, outcomes and collision probabilities stored, about 100 B for three joints; a
#: state of n joints may hold 32 * (n + 1) B), plus its texts (parameter set, scene)
POLICY_BYTES_PER_STATE_JOINT, POLICY_TEXT_BYTES = 32, 16 << 20
MADE_BY = "an .npz written by 'armtwin train'"
_REQUIRED = {"meta", "ps_toml", "scene", "lower", "upper", "bins", "goal", "collides", "goal_states", "policy"}
_OPTIONAL = {"motion_up", "motion_collides", "next_state", "tcp", "outcome", "value", "value_levels", "value_code",
             "collision_probability", "motion_collision_probability", "approach_q", "approach_branch"}
_PROBABILITIES = ("collision_probability", "motion_collision_probability")


class PolicyFile:
    """A loaded policy file (see the module docstring). ``ps`` is the parameter set parsed from
    the stored TOML; ``scene()`` rebuilds the scene; ``table`` is the stored table, and
    ``collides``, ``next_state``, ``motion_collides``, ``tcp``, ``outcome`` read through it.
    ``collision_probability`` (S,) / ``motion_collision_probability`` (S, 2n) and ``uncertainty``
    (``{"samples", "seed", "robust"}``) are None unless it was trained with ``--samples``."""

    def __init__(self, *, grid: Grid, ps_toml: str, urdf_hash: str, scene_data: dict, scene_hash: str,
                 goal: np.ndarray, tolerance: float, planner: str, gamma: float, rewards: tuple,
                 table: Table, goal_mask: np.ndarray, policy: np.ndarray, value: np.ndarray,
                 outcome: np.ndarray | None = None, collision_probability: np.ndarray | None = None,
                 motion_collision_probability: np.ndarray | None = None, uncertainty: dict | None = None,
                 approach=None):
        self.grid, self.ps_toml, self.urdf_hash = grid, ps_toml, urdf_hash
        self.scene_data, self.scene_hash = scene_data, scene_hash
        self.goal, self.tolerance, self.planner, self.gamma, self.rewards = goal, tolerance, planner, gamma, rewards
        self.table, self.goal_mask, self.policy, self.value = table, goal_mask, policy, value
        self._outcome = outcome
        self.collision_probability, self.motion_collision_probability = collision_probability, motion_collision_probability
        self.uncertainty = uncertainty
        #: the exact final approach (:class:`armtwin.rl.approach.Approach`: the IK branch each goal
        #: state joins); None in files trained without it, whose plans end on the grid
        self.approach = approach

    @cached_property
    def ps(self) -> "Robot":
        return parse_robot_toml(self.ps_toml, "<policy file>")

    def __getattr__(self, name: str) -> np.ndarray:
        if name in ("collides", "next_state", "motion_collides", "tcp"):     # the table's arrays
            return getattr(self.table, name)
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    @property
    def outcome(self) -> np.ndarray:
        if self._outcome is None:
            self._outcome = outcomes(self.table, self.goal_mask)
        return self._outcome

    def scene(self) -> "Scene":
        """The scene the policy was trained in (mesh files must still be where they were)."""
        return scene_from_data(self.scene_data, self.scene_hash)


# --------------------------------------------------------------------------- scenes as data
def scene_data(scene: Any) -> dict:
    """A scene as JSON-able data that rebuilds it exactly (mesh paths are absolute)."""
    obstacles = []
    for ob in scene.obstacles:
        d = {"name": ob.name, "shape": ob.shape, "position": list(ob.position), "rpy": list(ob.rpy),
             "size": None if ob.size is None else list(ob.size), "radius": ob.radius, "length": ob.length,
             "mesh_file": None if ob.mesh_file is None else str(Path(ob.mesh_file).resolve()),
             "scale": ob.scale, "mesh_sha256": ob.mesh_sha256}
        obstacles.append(d)
    return {"name": scene.name, "ground_z": scene.ground_z, "obstacles": obstacles}


def _vec3(v) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)       # ValueError unless three numbers
    return x, y, z


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: how the files that hold a scene as data name themselves: (noun, made, the command that makes them)
_HOLDERS = {"policy": ("policy", "trained", "armtwin train"), "task": ("task", "planned", "armtwin pick-place -o"),
            "path": ("path", "planned", "armtwin train")}


def scene_from_data(data: dict, want_hash: str | None = None, files: bool = True, holder: str = "policy") -> "Scene":
    """Rebuild a scene from :func:`scene_data`; ArmtwinError when the data is malformed, the
    scene's hash differs from ``want_hash``, or (with ``files``) a mesh file is missing or changed.
    ``holder`` (``"policy"``, ``"task"`` or ``"path"``) names the file in the messages."""
    from armtwin.twin import Obstacle, Scene

    noun, made, command = _HOLDERS[holder]

    try:
        obstacles = []
        for d in data["obstacles"]:
            ob = Obstacle(name=str(d["name"]), shape=str(d["shape"]), position=_vec3(d["position"]), rpy=_vec3(d["rpy"]),
                          size=None if d["size"] is None else _vec3(d["size"]),
                          radius=None if d["radius"] is None else float(d["radius"]),
                          length=None if d["length"] is None else float(d["length"]),
                          mesh_file=None if d["mesh_file"] is None else str(d["mesh_file"]),
                          scale=float(d["scale"]), mesh_sha256=None if d["mesh_sha256"] is None else str(d["mesh_sha256"]))
            if ob.shape not in ("box", "sphere", "cylinder", "mesh"):
                raise ValueError(f"obstacle {ob.name!r}: shape {ob.shape!r}")
            obstacles.append(ob)
        gz = data["ground_z"]
        scene = Scene(name=str(data["name"]), obstacles=tuple(obstacles), ground_z=None if gz is None else float(gz),
                      source="<policy file>")
    except (KeyError, TypeError, ValueError) as exc:
        raise ArmtwinError(f"the {noun} file's scene is damaged (bad {exc}); expected the scene data "
                           f"'{command}' writes") from None
    if want_hash is not None and scene.hash() != want_hash:
        raise ArmtwinError(f"the {noun} file's scene does not match its stored scene hash; the file is damaged")
    for ob in scene.obstacles if files else ():
        if ob.shape != "mesh":
            continue
        path = Path(ob.mesh_file or "")
        if not path.is_file():
            raise ArmtwinError(f"the {noun}'s scene needs mesh file {path} (obstacle {ob.name!r}); it is not "
                               f"there any more: expected it where the scene was {made}")
        if _file_sha256(path) != ob.mesh_sha256:
            raise ArmtwinError(f"mesh file {path} (obstacle {ob.name!r}) changed since the {noun} was {made}; "
                               f"expected the same mesh ({'retrain the policy' if holder == 'policy' else 'plan it again'})")
    return scene


# --------------------------------------------------------------------------- writing
def _value_arrays(value) -> dict:
    value = np.asarray(value, dtype=np.float64)
    levels, code = np.unique(value, return_inverse=True)
    if len(levels) <= 1 << 16:
        return {"value_levels": levels, "value_code": code.astype(np.uint8 if len(levels) <= 256 else np.uint16)}
    return {"value": value}


def save_policy(path: Any, *, ps: "Robot", scene: Any, table: "Table", goal: ArrayLike, tolerance: float,
                outcome: ArrayLike, result: Any, gamma: float, rewards: Sequence[float], goal_mask: ArrayLike | None = None,
                probabilities: Any = None, robust: float | None = None, approach: Any = None) -> None:
    """Write a policy file atomically (``table``: a Table; ``result``: a PlanResult; ``outcome``
    the planner's outcomes; ``goal_mask`` the goal region, else the states its successes enter;
    ``probabilities``: a :class:`~armtwin.rl.uncertainty.CollisionProbabilities` and the
    ``robust`` threshold the plan used; ``approach``: the exact final approach,
    :class:`~armtwin.rl.approach.Approach`, whose goal region is ``goal_mask``)."""
    g = table.grid
    S = g.n_states
    outcome = np.asarray(outcome, dtype=np.int8)
    if goal_mask is None:
        goal_mask = np.zeros(S, dtype=bool)
        goal_mask[table.next_state[outcome == SUCCESS]] = True
    goal_mask = np.asarray(goal_mask, dtype=bool)
    meta = {"format": FORMAT, "urdf_hash": table.meta.get("urdf_hash") or ps.urdf_hash(),
            "scene_hash": scene.hash(), "planner": result.planner, "gamma": float(gamma),
            "rewards": [float(r) for r in rewards], "tolerance": float(tolerance), "robot": ps.name,
            "joint_names": list(ps.joint_names), "iterations": int(result.iterations)}
    arrays = {"collides": pack(table.collides), "goal_states": np.flatnonzero(goal_mask).astype(np.int32),
              "policy": np.asarray(result.policy, np.int8), **_value_arrays(result.value)}
    if table.motion_up is not None:
        arrays["motion_up"] = pack(table.motion_up)
    else:
        arrays["motion_collides"] = pack(table.motion_collides)
    if not table.grid_moves:
        arrays["next_state"] = table.next_state
    if not table.tcp_derived:
        arrays["tcp"] = table.tcp
    if not np.array_equal(outcomes(table, goal_mask), outcome):
        arrays["outcome"] = outcome
    if approach is not None:
        if not np.array_equal(approach.mask, goal_mask):
            raise ArmtwinError("the exact approach's goal region differs from the policy's goal states")
        arrays.update(approach.arrays())
    if probabilities is not None:
        arrays["collision_probability"] = np.asarray(probabilities.state, dtype=np.float32)
        arrays["motion_collision_probability"] = np.asarray(probabilities.motion, dtype=np.float32)
        meta["uncertainty"] = {"samples": int(probabilities.samples), "seed": int(probabilities.seed),
                               "robust": float(0.0 if robust is None else robust)}
    atomic_write(path, npz_bytes(dict(meta=np.array(json.dumps(meta)), ps_toml=np.array(ps.to_toml()),
                                      scene=np.array(json.dumps(scene_data(scene))), lower=g.lower, upper=g.upper,
                                      bins=g.bins.astype(np.int64), goal=np.asarray(goal, dtype=np.float64), **arrays)))


# --------------------------------------------------------------------------- reading
def grid_states(bins) -> tuple[int, int]:
    """``(states, joints)`` of a grid of ``bins`` as a file stores them (one whole number >= 2
    per joint, at most 64 joints), or a ValueError."""
    b = np.asarray(bins)
    if b.dtype.kind not in "iu" or b.ndim != 1 or not 1 <= len(b) <= 64 or np.any(b < 2) or np.any(b > 2**31):
        raise ValueError(f"bins holds {b.dtype} of shape {b.shape}; expected one whole number >= 2 per joint")
    n = 1
    for v in b.tolist():
        n *= int(v)
    return n, len(b)


def _read(path) -> dict:
    """The arrays of a policy file, its directory checked first: known entries only, and no more
    bytes than a policy of the grid it claims holds (a zip bomb is refused before it inflates)."""
    with NpzArchive(path, "policy file", MADE_BY) as z:
        z.check_entries(_REQUIRED | _OPTIONAL | {CHECKSUM_ENTRY})
        if "bins" in z.names:
            try:
                states, joints = grid_states(z.read("bins", limit=4096))
            except ValueError as exc:
                raise ArmtwinError(f"{path}: damaged policy file ({exc}); expected {MADE_BY}") from None
            per_state = POLICY_BYTES_PER_STATE_JOINT * (joints + 1)
            z.check_size(per_state * states + POLICY_TEXT_BYTES,
                         f"at most {per_state} B per state of its {states:,}-state grid of {joints} joints and "
                         f"{POLICY_TEXT_BYTES >> 20} MiB of text")
        else:                  # no grid: what is there is read only to say what the file is (an older format)
            z.check_size(POLICY_TEXT_BYTES, f"at most {POLICY_TEXT_BYTES >> 20} MiB without a grid")
        data = z.read_all()
        z.verify(data, required=False)        # load_policy requires one of the current format
    return data


_KIND_NAMES = {"f": "floats", "i": "integers", "u": "unsigned integers", "iu": "integers"}


def _array(data, name, kinds: str, shape=None) -> np.ndarray:
    a = data[name]
    if a.dtype.kind not in kinds or (shape is not None and a.shape != shape):
        want = _KIND_NAMES.get(kinds, kinds) + ("" if shape is None else f" of shape {shape}")
        raise ValueError(f"{name} holds {a.dtype} of shape {a.shape}; expected {want}")
    return a


def _text(data, name) -> str:
    a = data[name]
    if a.dtype.kind != "U" or a.shape != ():
        raise ValueError(f"{name} holds {a.dtype} of shape {a.shape}; expected text")
    return str(a)


def _number(meta, name, lo=-np.inf, hi=np.inf, open_=False) -> float:
    v = meta[name]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or \
            not (lo < v < hi if open_ else lo <= v <= hi):
        raise ValueError(f"meta {name} is {v!r}; expected a finite number in {'(' if open_ else '['}{lo}, {hi}{')' if open_ else ']'}")
    return float(v)


def _parse(path, data: dict, ps):
    keys = set(data)
    missing, extra = sorted(_REQUIRED - keys), sorted(keys - _REQUIRED - _OPTIONAL)
    if missing or extra:
        raise ValueError(f"{'missing entries ' + ', '.join(missing) if missing else 'unknown entries ' + ', '.join(extra)}")
    meta = parse_json(_text(data, "meta"), "meta")
    if not isinstance(meta, dict):
        raise ValueError(f"meta (a JSON {type(meta).__name__}, expected an object)")
    n = int(np.shape(data["lower"])[0]) if np.ndim(data["lower"]) == 1 else -1
    if not 1 <= n <= 64:
        raise ValueError(f"lower holds {np.shape(data['lower'])} values; expected one per joint")
    grid = Grid(_array(data, "lower", "f", (n,)), _array(data, "upper", "f", (n,)), _array(data, "bins", "iu", (n,)))
    S, A = grid.n_states, grid.n_actions
    goal = _array(data, "goal", "f", (3,)).astype(float)
    if not np.all(np.isfinite(goal)):
        raise ValueError(f"goal is {goal.tolist()}; expected three finite numbers")
    rewards = meta["rewards"]
    if not isinstance(rewards, list) or len(rewards) != 3:
        raise ValueError(f"meta rewards is {rewards!r}; expected three numbers")
    rewards = tuple(_number({"r": r}, "r") for r in rewards)
    planner = meta["planner"]
    if planner not in PLANNERS:
        raise ValueError(f"meta planner is {planner!r}; expected one of {', '.join(PLANNERS)}")
    urdf_hash, scene_hash = meta["urdf_hash"], meta["scene_hash"]
    if not (isinstance(urdf_hash, str) and isinstance(scene_hash, str)):
        raise ValueError("meta hashes are not text; expected sha256 hex digests")
    file_ps = parse_robot_toml(_text(data, "ps_toml"), f"{path}: stored parameter set")
    names = meta.get("joint_names", list(file_ps.joint_names) if file_ps.nq == n else None)
    if names != list(file_ps.joint_names) or file_ps.nq != n:
        raise ValueError(f"the grid has {n} joints and meta joint_names {names!r}; the stored robot "
                         f"{file_ps.name!r} has {list(file_ps.joint_names)}")
    if file_ps.urdf_hash() != urdf_hash:
        if file_ps.kind == "urdf":
            raise ArmtwinError(f"{path}: the URDF {file_ps.source} changed since the policy was trained (its hash "
                               f"differs); expected the same file: retrain with 'armtwin train'")
        raise ArmtwinError(f"{path}: the stored parameter set does not match the stored URDF hash; the file is damaged")
    if ps is not None and ps.urdf_hash() != urdf_hash:
        raise ArmtwinError(f"{path} was trained for robot {file_ps.name!r} (URDF {urdf_hash[:12]}); "
                           f"expected one for {ps.name!r} (URDF {ps.urdf_hash()[:12]})")
    scene = parse_json(_text(data, "scene"), "scene")
    if not isinstance(scene, dict):
        raise ValueError(f"scene is a JSON {type(scene).__name__}; expected an object")
    collides = unpack(data["collides"], (S,), "collides")
    kw = {}
    if "motion_up" in data:
        kw["motion_up"] = unpack(data["motion_up"], (S, n), "motion_up")
    else:
        kw["motion_collides"] = unpack(data["motion_collides"], (S, A), "motion_collides")
    if "next_state" in data:
        ns = _array(data, "next_state", "i", (S, A))
        if ns.min() < 0 or ns.max() >= S:
            raise ValueError(f"next_state refers to states outside 0..{S - 1}")
        kw["next_state"] = ns
    if "tcp" in data:
        tcp = _array(data, "tcp", "f", (S, 3))
        if not np.all(np.isfinite(tcp)):
            raise ValueError("tcp holds non-finite numbers; expected positions in metres")
        kw["tcp"] = tcp
    else:
        kw["tcp_fn"] = partial(grid_tcp, file_ps, grid)
    table = Table(grid, collides=collides, **kw)
    gs = _array(data, "goal_states", "iu")
    if gs.ndim != 1 or len(gs) == 0 or gs.min() < 0 or gs.max() >= S or np.any(np.diff(gs) <= 0):
        raise ValueError(f"goal_states must be sorted distinct states in 0..{S - 1}")
    goal_mask = np.zeros(S, dtype=bool)
    goal_mask[gs] = True
    if collides[gs].any():
        raise ValueError("a goal state collides; expected free goal states")
    policy = _array(data, "policy", "i", (S,))
    if policy.min() < 0 or policy.max() >= A:
        raise ValueError(f"policy holds actions outside 0..{A - 1}")
    if "value" in data:
        value = _array(data, "value", "f", (S,)).astype(np.float64)
    else:
        levels, code = _array(data, "value_levels", "f"), _array(data, "value_code", "u", (S,))
        if levels.ndim != 1 or len(levels) == 0 or code.max() >= len(levels):
            raise ValueError(f"value_code refers to levels outside 0..{len(levels) - 1}")
        value = levels.astype(np.float64)[code]
    if not np.all(np.isfinite(value)):
        raise ValueError("value holds non-finite numbers")
    probabilities = _probabilities(data, meta, S, A)
    outcome = None
    if "outcome" in data:
        outcome = _array(data, "outcome", "i", (S, A))
        if not np.all(np.isin(outcome, (SUCCESS, FAILURE, NEUTRAL))):
            raise ValueError(f"outcome holds codes other than {SUCCESS}, {FAILURE}, {NEUTRAL} (success, failure, neutral)")
    if outcome is not None or probabilities:
        outcome = _checked_outcome(table, goal_mask, outcome, probabilities)
    approach = None
    if ("approach_q" in data) != ("approach_branch" in data):
        raise ValueError("the exact approach comes as approach_q with approach_branch; got only one of them")
    if "approach_q" in data:
        from .approach import approach_from_arrays

        approach = approach_from_arrays(grid, goal_mask, goal, data["approach_q"], data["approach_branch"], file_ps.tcp)
    return PolicyFile(grid=grid, ps_toml=_text(data, "ps_toml"), urdf_hash=urdf_hash, scene_data=scene,
                      scene_hash=scene_hash, goal=goal, tolerance=_number(meta, "tolerance", 0.0, open_=True),
                      planner=planner, gamma=_number(meta, "gamma", 0.0, 1.0, open_=True), rewards=rewards,
                      table=table, goal_mask=goal_mask, policy=policy.astype(np.int8), value=value, outcome=outcome,
                      approach=approach, **probabilities)


def _checked_outcome(table: Table, goal_mask: np.ndarray, stored, probabilities: dict) -> np.ndarray:
    """The outcomes a plan of this file follows, checked against its table: a stored ``outcome``
    never calls free a move the table says collides, and with collision probabilities it is the
    one ``train`` planned on (:func:`~armtwin.rl.uncertainty.robust_table` at the stored
    ``robust`` threshold), so neither the outcomes nor the probabilities can be edited apart."""
    nominal = outcomes(table, goal_mask)
    got = nominal if stored is None else stored
    freed = (nominal == FAILURE) & (got != FAILURE)
    if freed.any():
        s, a = (int(v[0]) for v in np.nonzero(freed))
        raise ValueError(f"outcome calls {int(freed.sum())} colliding moves free (state {s}, action {a} first); "
                         "expected a failure wherever the table collides")
    if probabilities:
        from .uncertainty import CollisionProbabilities, robust_table

        u = probabilities["uncertainty"]
        probs = CollisionProbabilities(probabilities["collision_probability"],
                                       probabilities["motion_collision_probability"], u["samples"], u["seed"],
                                       np.zeros((u["samples"], 0)))
        want = outcomes(robust_table(table, probs, u["robust"]), goal_mask)
        if not np.array_equal(got, want):
            n = int(np.count_nonzero(got != want))
            raise ValueError(f"outcome differs in {n} moves from the robust plan's (the collision probabilities at "
                             f"threshold {u['robust']:g}); expected the outcomes 'train --samples' stored")
    return np.array(got, dtype=np.int8)


def _probabilities(data: dict, meta: dict, S: int, A: int) -> dict:
    """The collision probabilities of a policy trained with --samples (both arrays, or neither)."""
    have = [k for k in _PROBABILITIES if k in data]
    if not have:
        return {}
    if len(have) == 1 or not isinstance(meta.get("uncertainty"), dict):
        raise ValueError("collision probabilities come as both arrays with meta uncertainty; got only "
                         + ", ".join(have + (["meta uncertainty"] if isinstance(meta.get("uncertainty"), dict) else [])))
    out: dict = {}
    for name, shape in zip(_PROBABILITIES, ((S,), (S, A))):
        a = _array(data, name, "f", shape).astype(np.float32)
        if not np.all(np.isfinite(a)) or a.min() < 0 or a.max() > 1:
            raise ValueError(f"{name} holds values outside 0..1; expected probabilities")
        out[name] = a
    u = meta["uncertainty"]
    out["uncertainty"] = {"samples": int(_number(u, "samples", 1)), "seed": int(_number(u, "seed", 0)),
                          "robust": _number(u, "robust", 0.0, 1.0)}
    return out


def load_policy(path: Any, ps: Robot | None = None) -> PolicyFile:
    """Read and validate a policy file; with ``ps`` also check it was made for that robot
    (same URDF). Damaged files, files of an older format or for another robot raise ArmtwinError."""
    data = _read(path)
    fmt, what = None, "no meta entry"
    if "meta" in data and data["meta"].dtype.kind == "U" and data["meta"].shape == ():
        try:
            meta = parse_json(str(data["meta"]), "meta")
            fmt = meta.get("format") if isinstance(meta, dict) else None
            what = f"format {str(fmt)[:40]!r}" if isinstance(meta, dict) else \
                f"its meta is a JSON {type(meta).__name__}, not an object"
        except ArmtwinError as exc:
            what = f"its meta is not JSON: {str(exc).split(': ', 1)[-1]}"
    if fmt in OLD_FORMATS:
        raise ArmtwinError(f"{path} is a policy file of the older format {fmt}; expected {FORMAT}: "
                           "retrain it with 'armtwin train'")
    if fmt != FORMAT:
        raise ArmtwinError(f"{path}: not a policy file of format {FORMAT} ({what}); "
                           "expected an .npz written by 'armtwin train'")
    if CHECKSUM_ENTRY not in data:
        raise ArmtwinError(f"{path}: damaged policy file (no checksum entry); expected {MADE_BY}")
    data = {k: v for k, v in data.items() if k != CHECKSUM_ENTRY}
    try:
        pf = _parse(path, data, ps)
        scene_from_data(pf.scene_data, pf.scene_hash, files=False)    # the scene must rebuild
    except ArmtwinError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ArmtwinError(f"{path}: damaged policy file ({exc})") from None
    except KeyError as exc:
        raise ArmtwinError(f"{path}: damaged policy file (no {exc}); expected an .npz written by "
                           "'armtwin train'") from None
    except (ValueError, TypeError, IndexError) as exc:
        raise ArmtwinError(f"{path}: damaged policy file ({exc}); expected an .npz written by "
                           "'armtwin train'") from None
    return pf
