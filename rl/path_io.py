"""Path files (.npz): a lattice plan that ``run``, ``execute``, ``view`` and ``explain`` read like
a policy file — the robot and the scene pinned, every entry checked on load.

Format ``armtwin-path-1`` (compressed npz):

- ``meta``: a JSON object: format, robot, URDF and scene hashes, ``planner`` (``"lattice"``),
  ``reason`` (why the lattice search ran), ``epsilon``, ``tolerance`` (m, what counts as reached),
  ``tcp_error`` (m, the final TCP's distance to the goal), the search's figures (``search``);
- ``ps_toml``: the robot's TOML text; ``scene``: the scene as JSON data with mesh files by
  absolute path and checksum (as a policy file holds it); ``joint_names``;
- the lattice (``lower``, ``upper``, ``bins``), ``goal`` (x, y, z), ``start`` (n,);
- ``path_q`` (N, n): the joint waypoints, ``start`` first and the goal's IK branch last, each
  joined to the next by a straight segment the twin proved free; ``states``: the lattice states
  the search went through.

Checked on load: no entry missing or unknown; the stored robot's URDF hash; the scene rebuilds to
its hash and its mesh files are unchanged; every waypoint finite and within the joint limits and
the lattice; the path starts at ``start``; the last waypoint's TCP (the stored robot's model) within
the IK tolerance of ``goal``, and ``tcp_error`` what it is.
"""

from __future__ import annotations

import json

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import CHECKSUM_ENTRY, atomic_write, npz_bytes

from .ik import IK_TOLERANCE_M

PATH_FORMAT = "armtwin-path-1"
#: the entries of a path file (nothing else is read), what they inflate to at most, and its meta's size
PATH_FILE_ENTRIES = ("meta", "ps_toml", "scene", "joint_names", "lower", "upper", "bins", "goal", "start", "path_q",
                     "states", "checksum")
MAX_PATH_FILE_BYTES = 64 << 20
MAX_META_BYTES = 1 << 20
PATH_MADE_BY = "a path file written by 'armtwin train' (its lattice mode)"
_ENTRIES = {"meta", "ps_toml", "scene", "joint_names", "lower", "upper", "bins", "goal", "start", "path_q", "states"}


class PathPlanFile:
    """A loaded path file (see the module docstring): ``ps`` the robot, ``scene()`` its scene,
    ``lattice`` (:class:`~armtwin.rl.lattice.Lattice`), ``goal``, ``start``, ``path_q``,
    ``states``, ``tolerance``, ``tcp_error`` and ``meta``."""

    def __init__(self, *, ps, scene_data, scene_hash, lattice, goal, start, path_q, states, meta):
        self.ps, self.scene_data, self.scene_hash, self.lattice = ps, scene_data, scene_hash, lattice
        self.goal, self.start, self.path_q, self.states, self.meta = goal, start, path_q, states, meta
        self.tolerance = float(meta["tolerance"])
        self.tcp_error = float(meta["tcp_error"])
        self.planner = str(meta["planner"])

    def scene(self):
        from .policy_io import scene_from_data

        return scene_from_data(self.scene_data, self.scene_hash, holder="path")


def joint_names(ps) -> list[str]:
    """The robot's joint names, base to tip (a parameter set's: its family's)."""
    names = getattr(ps, "joint_names", None)
    if names is None:
        names = ps.family.joint_names
    return [str(v) for v in names]


def is_path_file(path) -> bool:
    """Whether ``path`` is an .npz whose meta names :data:`PATH_FORMAT` (False for anything else;
    only the ``meta`` entry is read, and only when the zip directory says it is small)."""
    import os
    import zipfile

    try:
        if not os.path.isfile(path):
            return False
        with zipfile.ZipFile(path) as zf:
            info = zf.getinfo("meta.npy")
            if info.file_size > MAX_META_BYTES:
                return False
            with zf.open(info) as f:
                meta = json.loads(str(np.lib.format.read_array(f, allow_pickle=False)))
    except Exception:       # not an npz, not JSON: not a path file (the other readers say why)
        return False
    return isinstance(meta, dict) and meta.get("format") == PATH_FORMAT


def save_path_file(path, *, ps, scene, lattice, goal, start, path_q, states, tolerance: float, reason: str,
                   search: dict) -> None:
    """Write a path file atomically (see the module docstring)."""
    from .policy_io import scene_data

    path_q = np.asarray(path_q, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64).reshape(3)
    tcp_error = float(np.linalg.norm(np.asarray(ps.tcp(path_q[-1]), dtype=float) - goal))
    names = joint_names(ps)
    meta = {"format": PATH_FORMAT, "robot": ps.name, "urdf_hash": ps.urdf_hash(), "scene_hash": scene.hash(),
            "planner": "lattice", "reason": str(reason), "epsilon": float(search.get("epsilon", 0.0)),
            "tolerance": float(tolerance), "tcp_error": tcp_error, "search": search}
    atomic_write(path, npz_bytes(dict(
        meta=np.array(json.dumps(meta)), ps_toml=np.array(ps.to_toml()),
        scene=np.array(json.dumps(scene_data(scene))), joint_names=np.array(names),
        lower=np.asarray(lattice.lower, dtype=np.float64), upper=np.asarray(lattice.upper, dtype=np.float64),
        bins=np.asarray(lattice.bins, dtype=np.int64), goal=goal, start=np.asarray(start, dtype=np.float64),
        path_q=path_q, states=np.asarray(states, dtype=np.int64))))


def load_path_file(path) -> PathPlanFile:
    """Read and check a path file; ArmtwinError (one line, naming the file) when it is damaged.
    The archive's directory is read first: only a path file's own entries, inflating to at most
    :data:`MAX_PATH_FILE_BYTES`, with the checksum over them (:class:`armtwin.io.NpzArchive`)."""
    from armtwin.io import NpzArchive

    with NpzArchive(path, "path file", PATH_MADE_BY) as z:
        z.check_entries(PATH_FILE_ENTRIES)
        z.check_size(MAX_PATH_FILE_BYTES, "at most")
        data = z.read_all()
        z.verify(data, required=True)
    data.pop(CHECKSUM_ENTRY, None)
    try:
        return _parse(path, data)
    except ArmtwinError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ArmtwinError(f"{path}: damaged path file ({exc})") from None
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise ArmtwinError(f"{path}: damaged path file ({exc}); expected an .npz written by 'armtwin train'") from None


def _text(data, name) -> str:
    a = data[name]
    if a.dtype.kind != "U" or a.shape != ():
        raise ValueError(f"{name} holds {a.dtype} of shape {a.shape}; expected text")
    return str(a)


def _floats(data, name, shape) -> np.ndarray:
    a = data[name]
    if a.dtype.kind != "f" or (shape is not None and a.shape != shape) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds {a.dtype} of shape {a.shape}; expected finite floats"
                         + (f" of shape {shape}" if shape is not None else ""))
    return a.astype(np.float64)


def _parse(path, data: dict) -> PathPlanFile:
    from armtwin.urdf.params import parse_robot_toml

    from .lattice_grid import Lattice
    from .policy_io import scene_from_data

    keys = set(data)
    missing, extra = sorted(_ENTRIES - keys), sorted(keys - _ENTRIES)
    if missing or extra:
        raise ValueError("missing entries " + ", ".join(missing) if missing else "unknown entries " + ", ".join(extra))
    meta = json.loads(_text(data, "meta"))
    if not isinstance(meta, dict) or meta.get("format") != PATH_FORMAT:
        raise ValueError(f"meta is not a {PATH_FORMAT} object")
    for key in ("tolerance", "tcp_error", "epsilon"):
        v = meta.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            raise ValueError(f"meta {key} is {v!r}; expected a finite number >= 0")
    if not float(meta["tolerance"]) > 0:
        raise ValueError(f"meta tolerance is {meta['tolerance']!r}; expected a distance > 0 m")
    if meta.get("planner") != "lattice" or not isinstance(meta.get("reason"), str) or \
            not isinstance(meta.get("search"), dict):
        raise ValueError("meta planner, reason and search are not the lattice's")
    ps = parse_robot_toml(_text(data, "ps_toml"), f"{path}: stored robot")
    if ps.urdf_hash() != meta.get("urdf_hash"):
        raise ArmtwinError(f"{path}: the stored robot does not match the stored URDF hash; the file is damaged")
    n = len(ps.lower)
    names = [str(v) for v in np.asarray(data["joint_names"]).reshape(-1)]
    want = joint_names(ps)
    if len(names) != n or names != want:
        raise ValueError(f"joint_names {names} are not the stored robot's {n} joints")
    scene = json.loads(_text(data, "scene"))
    if not isinstance(scene, dict) or not isinstance(meta.get("scene_hash"), str):
        raise ValueError("scene is not a JSON object with meta scene_hash")
    scene_from_data(scene, meta["scene_hash"], holder="path")          # rebuilds, pinned, mesh files unchanged
    b = data["bins"]
    if b.dtype.kind not in "iu" or b.shape != (n,):
        raise ValueError(f"bins holds {b.dtype} of shape {b.shape}; expected {n} integers")
    lattice = Lattice(_floats(data, "lower", (n,)), _floats(data, "upper", (n,)), b.astype(np.int64))
    if np.any(lattice.lower < ps.lower - 1e-9) or np.any(lattice.upper > ps.upper + 1e-9):
        raise ValueError("the lattice exceeds the stored robot's joint limits")
    goal = _floats(data, "goal", (3,))
    start = _floats(data, "start", (n,))
    path_q = _floats(data, "path_q", None)
    if path_q.ndim != 2 or path_q.shape[1] != n or len(path_q) < 1:
        raise ValueError(f"path_q has shape {path_q.shape}; expected (N, {n}) joint waypoints")
    for i, q in enumerate(path_q):
        lattice.check_q(q, f"path_q waypoint {i + 1}")
    if not np.allclose(path_q[0], start, atol=1e-12, rtol=0):
        raise ValueError("path_q does not start at start")
    err = float(np.linalg.norm(np.asarray(ps.tcp(path_q[-1]), dtype=float) - goal))
    if err > IK_TOLERANCE_M + 1e-9 or abs(err - float(meta["tcp_error"])) > 1e-9:
        raise ValueError(f"the last waypoint's TCP is {1000 * err:.4g} mm from the goal; expected the stored tcp_error "
                         f"within the IK tolerance ({1000 * IK_TOLERANCE_M:g} mm)")
    states = data["states"]
    if states.dtype.kind not in "iu" or states.ndim != 1 or (len(states) and
                                                           (states.min() < 0 or states.max() >= lattice.n_states)):
        raise ValueError(f"states must be lattice states 0..{lattice.n_states - 1}")
    return PathPlanFile(ps=ps, scene_data=scene, scene_hash=meta["scene_hash"], lattice=lattice, goal=goal, start=start,
                        path_q=path_q, states=states.astype(np.int64), meta=meta)
