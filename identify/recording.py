"""Recordings as data: joint states and TCP measurements from armtwin's logs, MCAP files and ROS
bags, and the poses identification takes from them.

- :func:`read_joint_track` reads a topic of ``sensor_msgs/msg/JointState`` (default
  ``/joint_states``) from an ``.mcap`` file (mcap + mcap-ros2-support) or a ROS 2 bag folder,
  ``.db3`` or ROS 1 ``.bag`` (rosbags), or the samples of an armtwin CSV / JSON-lines log. Joints
  are taken by name: every joint of the robot must be in every message (others, a gripper, are
  ignored). Stamps are the messages' ``header.stamp`` (their log time when the stamps are zero),
  in Unix seconds, and must not go backwards.
- :func:`read_point_track` reads TCP measurements from a topic of ``geometry_msgs/msg/PointStamped``,
  ``PoseStamped``, ``PoseWithCovarianceStamped`` (its position variances become the standard
  errors) or ``TransformStamped``.
- :func:`recording_measurements` matches each TCP measurement with the joint state nearest in
  time, within ``tolerance_s``; measurements without one are counted, not used.
- :func:`observations_measurements` turns observations held in memory (what ``measure``
  publishes on the stream) into :class:`~armtwin.identify.measurements.Measurements`.

Every bad recording is one ``ArmtwinError`` line: a truncated or damaged MCAP file, a bag
without the topic, joint names that do not match the robot, stamps that go backwards.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn, Protocol, Sequence

import numpy as np

from armtwin.errors import ArmtwinError

from .measurements import LIMIT_SLACK, Measurements

__all__ = ["JointTrack", "PointTrack", "RecordingMatch", "ObservationLike", "read_joint_track", "read_point_track",
           "recording_measurements", "observations_measurements", "TCP_TYPES", "DEFAULT_TOLERANCE_S"]

#: how far apart in time (s) a TCP measurement and its joint state may be, by default
DEFAULT_TOLERANCE_S = 0.02
#: ROS 2 types a TCP topic may carry
TCP_TYPES = ("geometry_msgs/msg/PointStamped", "geometry_msgs/msg/PoseStamped",
             "geometry_msgs/msg/PoseWithCovarianceStamped", "geometry_msgs/msg/TransformStamped")
#: the largest armtwin log read (bytes)
MAX_LOG_BYTES = 2 * 1024 ** 3


@dataclass(frozen=True)
class JointTrack:
    """Joint states in time: ``t`` (N,) Unix s, ``q`` (N, n) in the order of ``names``, ``seq`` (N,)
    sequence numbers, ``valid`` (N,) False where the recording marks no fresh feedback, ``flags``
    per sample (armtwin logs), ``source`` what was read."""

    t: np.ndarray
    q: np.ndarray
    names: tuple[str, ...]
    seq: np.ndarray
    valid: np.ndarray
    flags: tuple[tuple[str, ...], ...]
    source: str

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class PointTrack:
    """TCP measurements in time: ``t`` (M,) Unix s, ``xyz`` (M, 3) m, ``sigma`` (M, 3) m or None."""

    t: np.ndarray
    xyz: np.ndarray
    sigma: np.ndarray | None
    source: str


@dataclass(frozen=True)
class RecordingMatch:
    """Poses matched from a recording: the measurements, how many TCP measurements had no joint
    state within ``tolerance_s`` (``unmatched``) and the largest time difference used."""

    measurements: Measurements
    unmatched: int
    tolerance_s: float
    max_dt_s: float
    total: int


class ObservationLike(Protocol):
    """What :func:`observations_measurements` reads of an observation (``armtwin.bridge.stream.Observation``)."""

    t: float
    q: np.ndarray
    tcp: np.ndarray
    sigma: np.ndarray | None


# --- reading messages ----------------------------------------------------------------------------
def _kind(path: Path) -> str:
    if path.is_dir():
        return "bag"
    ext = path.suffix.lower()
    if ext == ".mcap":
        return "mcap"
    if ext in (".db3", ".bag"):
        return "bag"
    if ext in (".csv", ".jsonl", ".json", ".ndjson"):
        return "log"
    raise ArmtwinError(f"cannot tell what {path} is; expected an .mcap file, a ROS bag (a folder with metadata.yaml, "
                       ".db3 or .bag) or an armtwin .csv / .jsonl log")


def _need_ros(what: str) -> NoReturn:
    raise ArmtwinError(f"reading {what} needs mcap, mcap-ros2-support and rosbags; install them with: "
                       "pip install 'armtwin[ros]'")


def _stamp(msg, log_ns: int) -> float:
    header = getattr(msg, "header", None)
    st = getattr(header, "stamp", None)
    if st is not None:
        sec, nsec = int(getattr(st, "sec", 0)), int(getattr(st, "nanosec", 0))
        if sec or nsec:
            return sec + nsec * 1e-9
    return log_ns * 1e-9


def _mcap_messages(path: Path, topic: str):
    """``(type, message, log time ns)`` of ``topic`` in an MCAP file, decoded by mcap-ros2-support."""
    try:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        _need_ros("MCAP files")
    out = []
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            if summary is None:
                raise McapError("it has no summary section")
            topics = {c.topic: summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else ""
                      for c in summary.channels.values()}
            if topic not in topics:
                raise ArmtwinError(f"{path} has no topic {topic}; its topics are {', '.join(sorted(topics)) or 'none'}")
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=[topic]):
                out.append((schema.name if schema is not None else "", decoded, message.log_time))
    except ArmtwinError:
        raise
    except OSError as exc:
        raise ArmtwinError(f"cannot read {path}: {exc.strerror or exc}") from None
    except Exception as exc:    # mcap raises McapError, EndOfFile, struct errors, zstd errors on damage
        raise ArmtwinError(f"{path} is not a complete MCAP file ({type(exc).__name__}: {exc}); it may be truncated "
                           "(a recording that was not closed) or damaged; expected an MCAP file written to the end")\
            from None
    return out


def _bag_messages(path: Path, topic: str):
    """``(type, message, log time ns)`` of ``topic`` in a ROS bag, by rosbags."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        _need_ros("ROS bags")
    out = []
    try:
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                names = sorted({c.topic for c in reader.connections})
                raise ArmtwinError(f"{path} has no topic {topic}; its topics are {', '.join(names) or 'none'}")
            for conn, ns, raw in reader.messages(connections=conns):
                out.append((conn.msgtype, reader.deserialize(raw, conn.msgtype), ns))
    except ArmtwinError:
        raise
    except Exception as exc:        # rosbags' ReaderError, AnyReaderError, a missing metadata.yaml ...
        raise ArmtwinError(f"cannot read the ROS bag {path} ({type(exc).__name__}: {exc}); expected a ROS 2 bag "
                           "folder with metadata.yaml, a .db3 or .mcap file, or a ROS 1 .bag") from None
    return out


def _messages(path, topic: str):
    p = Path(path)
    if not p.exists():
        raise ArmtwinError(f"{p}: no such recording; expected an .mcap file or a ROS bag")
    return _mcap_messages(p, topic) if _kind(p) == "mcap" else _bag_messages(p, topic)


def _check_monotonic(path, topic: str, t: np.ndarray) -> None:
    back = np.nonzero(np.diff(t) < 0)[0]
    if back.size:
        k = int(back[0]) + 1
        raise ArmtwinError(f"{path}, {topic}: the stamps go backwards at message {k + 1} ({t[k]:.6f} s after "
                           f"{t[k - 1]:.6f} s); expected stamps that never decrease")


# --- joint states --------------------------------------------------------------------------------
def read_joint_track(path, joint_names: Sequence[str], *, topic: str = "/joint_states") -> JointTrack:
    """The joint states of a recording for a robot with ``joint_names`` (see the module docstring)."""
    names = tuple(joint_names)
    p = Path(path)
    if p.exists() and not p.is_dir() and _kind(p) == "log":
        return _read_log(p, names)
    msgs = _messages(p, topic)
    if not msgs:
        raise ArmtwinError(f"{p}: topic {topic} has no messages; expected sensor_msgs/msg/JointState messages")
    t, q = np.empty(len(msgs)), np.empty((len(msgs), len(names)))
    for i, (typ, m, ns) in enumerate(msgs):
        have = list(getattr(m, "name", None) or [])
        pos = np.asarray(getattr(m, "position", []), dtype=float).reshape(-1)
        if not have or len(have) != len(pos):
            raise ArmtwinError(f"{p}, {topic}, message {i + 1}: {typ or 'the message'} has {len(have)} joint names "
                               f"and {len(pos)} positions; expected sensor_msgs/msg/JointState with a name per "
                               "position")
        missing = [n for n in names if n not in have]
        if missing:
            raise ArmtwinError(f"{p}, {topic}, message {i + 1}: joint names {have} do not match the robot's "
                               f"{list(names)} (missing {', '.join(missing)}); expected a recording of this robot")
        q[i] = [pos[have.index(n)] for n in names]
        t[i] = _stamp(m, ns)
    _check_monotonic(p, topic, t)
    n = len(msgs)
    return JointTrack(t=t, q=q, names=names, seq=np.arange(1, n + 1), valid=np.asarray(np.isfinite(q).all(axis=1)),
                      flags=((),) * n, source=f"{p} {topic}")


def _log_records(path: Path) -> list[dict]:
    from armtwin.io import read_text_file

    text = read_text_file(path, "log", limit=MAX_LOG_BYTES)
    if path.suffix.lower() == ".csv":
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        return [dict(r) for r in csv.DictReader(io.StringIO("\n".join(lines)))]
    out = []
    for i, line in enumerate(text.splitlines()):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ArmtwinError(f"{path}, line {i + 1}: not a JSON object ({exc.msg}); expected one sample per line") \
                from None
        if not isinstance(rec, dict):
            raise ArmtwinError(f"{path}, line {i + 1}: not a JSON object; expected one sample per line")
        out.append(rec)
    return out


def _number(v, where: str) -> float:
    if v is None or v == "":
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ArmtwinError(f"{where}: {v!r} is not a number; expected a decimal value") from None


def _read_log(path: Path, names: tuple[str, ...]) -> JointTrack:
    """An armtwin sample log: columns named by the joints (or ``q1..qn`` as older logs have them)."""
    recs = _log_records(path)
    if not recs:
        raise ArmtwinError(f"{path}: the log has no samples; expected rows of a mirror or execute log")
    first = recs[0]
    cols = list(names) if all(n in first for n in names) else [f"q{j + 1}" for j in range(len(names))]
    if not all(c in first for c in cols) or "t" not in first:
        raise ArmtwinError(f"{path}: the log's columns {list(first)[:12]} do not match the robot's joints "
                           f"{list(names)}; expected a log of this robot (columns {', '.join(names)}, t)")
    n = len(recs)
    t, q = np.empty(n), np.empty((n, len(names)))
    seq, valid, flags = np.arange(1, n + 1), np.ones(n, dtype=bool), []
    for i, r in enumerate(recs):
        where = f"{path}, sample {i + 1}"
        q[i] = [_number(r.get(c), f"{where}, column {c!r}") for c in cols]
        t[i] = _number(r.get("t"), f"{where}, column 't'")
        if not math.isfinite(t[i]):
            raise ArmtwinError(f"{where}, column 't': no time stamp; expected a finite time")
        if r.get("seq") not in (None, ""):
            seq[i] = int(_number(r.get("seq"), f"{where}, column 'seq'"))
        v = r.get("valid", True)
        valid[i] = v not in (False, "0", "false", "False")
        f = r.get("flags") or []
        flags.append(tuple(f) if isinstance(f, list) else tuple(x for x in str(f).split("|") if x))
    _check_monotonic(path, "t", t)
    return JointTrack(t=t, q=q, names=names, seq=seq, valid=valid, flags=tuple(flags), source=str(path))


# --- TCP measurements ----------------------------------------------------------------------------
def _position(typ: str, m) -> tuple[np.ndarray, np.ndarray | None]:
    if hasattr(m, "point"):                                  # PointStamped
        p = m.point
    elif hasattr(m, "transform"):                            # TransformStamped
        p = m.transform.translation
    elif hasattr(m, "pose") and hasattr(m.pose, "pose"):     # PoseWithCovarianceStamped
        cov = np.asarray(m.pose.covariance, dtype=float).reshape(-1)
        var = cov[[0, 7, 14]] if cov.size == 36 else np.zeros(3)
        p = m.pose.pose.position
        xyz = np.array([p.x, p.y, p.z], dtype=float)
        return xyz, (np.sqrt(var) if np.all(var > 0) else None)
    elif hasattr(m, "pose") and hasattr(m.pose, "position"):  # PoseStamped
        p = m.pose.position
    else:
        raise ArmtwinError(f"a TCP topic of type {typ or 'unknown'} has no position; expected one of "
                           f"{', '.join(TCP_TYPES)}")
    return np.array([p.x, p.y, p.z], dtype=float), None


def read_point_track(path, topic: str) -> PointTrack:
    """TCP measurements (positions, m, in the robot's base frame) from ``topic`` of a recording."""
    p = Path(path)
    msgs = _messages(p, topic)
    if not msgs:
        raise ArmtwinError(f"{p}: topic {topic} has no messages; expected TCP measurements ({', '.join(TCP_TYPES)})")
    t, xyz, sig = np.empty(len(msgs)), np.empty((len(msgs), 3)), []
    for i, (typ, m, ns) in enumerate(msgs):
        xyz[i], s = _position(typ, m)
        if not np.all(np.isfinite(xyz[i])):
            raise ArmtwinError(f"{p}, {topic}, message {i + 1}: the position {xyz[i].tolist()} is not finite; "
                               "expected a measured TCP in metres")
        sig.append(s)
        t[i] = _stamp(m, ns)
    _check_monotonic(p, topic, t)
    sigma = np.vstack(sig) if all(s is not None for s in sig) else None
    return PointTrack(t=t, xyz=xyz, sigma=sigma, source=f"{p} {topic}")


# --- poses for identification --------------------------------------------------------------------
def _check_limits(q: np.ndarray, limits, where) -> None:
    if limits is None:
        return
    lo, hi = np.asarray(limits.lower, dtype=float), np.asarray(limits.upper, dtype=float)
    slack = LIMIT_SLACK * (hi - lo)
    bad = np.nonzero(np.any((q < lo - slack) | (q > hi + slack), axis=1))[0]
    if bad.size:
        i = int(bad[0])
        raise ArmtwinError(f"{where(i)}: the joints {np.round(q[i], 4).tolist()} are outside this robot's limits "
                           f"[{np.round(lo, 4).tolist()}, {np.round(hi, 4).tolist()}]; expected a recording of this robot")


def recording_measurements(path, ps, *, tcp_topic: str, joint_topic: str = "/joint_states",
                           tolerance_s: float = DEFAULT_TOLERANCE_S) -> RecordingMatch:
    """Poses for identification from a recording: every TCP measurement on ``tcp_topic`` with the
    joint state on ``joint_topic`` nearest in time, if within ``tolerance_s`` (else counted in
    ``unmatched``). ``ps``: the robot (joint names, limits)."""
    if not tolerance_s >= 0 or not math.isfinite(tolerance_s):
        raise ArmtwinError(f"the time tolerance must be a finite number >= 0 s; got {tolerance_s}")
    joints = read_joint_track(path, ps.joint_names, topic=joint_topic)
    points = read_point_track(path, tcp_topic)
    idx = np.clip(np.searchsorted(joints.t, points.t), 1, max(len(joints) - 1, 1))
    cand = np.stack([idx - 1, np.minimum(idx, len(joints) - 1)], axis=1)
    dt = np.abs(joints.t[cand] - points.t[:, None])
    best = cand[np.arange(len(cand)), np.argmin(dt, axis=1)]
    gap = np.abs(joints.t[best] - points.t)
    ok = (gap <= tolerance_s) & joints.valid[best]
    if not np.any(ok):
        raise ArmtwinError(f"{path}: none of the {len(points.t)} TCP measurements on {tcp_topic} has a joint state on "
                           f"{joint_topic} within {tolerance_s * 1000:g} ms (the nearest is "
                           f"{np.min(gap) * 1000:.1f} ms away); expected both topics recorded on one clock")
    q = joints.q[best[ok]]
    rows = tuple(int(i) + 1 for i in np.nonzero(ok)[0])
    _check_limits(q, ps, lambda i: f"{path}, {tcp_topic} message {rows[i]}")
    meas = Measurements(q=q, tcp=points.xyz[ok].copy(), sigma=None if points.sigma is None else points.sigma[ok],
                        path=str(path), rows=rows)
    return RecordingMatch(measurements=meas, unmatched=int(np.count_nonzero(~ok)), tolerance_s=float(tolerance_s),
                          max_dt_s=float(np.max(gap[ok])), total=int(len(points.t)))


def observations_measurements(observations: Sequence[ObservationLike], *, limits=None,
                              source: str = "<observations>") -> Measurements:
    """:class:`Measurements` from observations in memory (``measure``'s stream), in their order;
    ``limits`` (a parameter set) checks the joints as :func:`read_measurements` does."""
    obs = list(observations)
    if not obs:
        raise ArmtwinError("no observations; expected at least one measured pose")
    q = np.vstack([np.asarray(o.q, dtype=float) for o in obs])
    tcp = np.vstack([np.asarray(o.tcp, dtype=float) for o in obs])
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(tcp))):
        raise ArmtwinError("an observation has non-finite joints or TCP; expected finite values")
    _check_limits(q, limits, lambda i: f"observation {i + 1}")
    sig = [o.sigma for o in obs]
    sigma = np.vstack([np.asarray(s, dtype=float) for s in sig]) if all(s is not None for s in sig) else None
    return Measurements(q=q, tcp=tcp, sigma=sigma, path=source, rows=tuple(range(1, len(obs) + 1)))


def recording_kind(path) -> str:
    """``mcap``, ``bag`` or ``log``: how :func:`read_joint_track` reads ``path``."""
    return _kind(Path(os.fspath(path)))
