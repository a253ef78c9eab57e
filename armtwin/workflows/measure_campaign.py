"""A measurement campaign: the poses to visit, where the TCP positions come from, and the run
that moves the arm through the safety layer — between poses along paths planned through the
twin's transition table (:mod:`armtwin.workflows.travel`), or on straight joint lines the twin
checks first — or asks the operator to move it, and appends one row per pose to a resumable CSV
(:func:`armtwin.bridge.measuring.measure`).

A poses file holds one joint state per line (the robot's joints base to tip), with an optional
header naming the columns: the robot's joint names (what ``suggest-poses`` writes) or the older
``q1 .. qn``; the columns may come in any order then.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from armtwin.errors import ArmtwinError


#: the largest poses file read (a million poses are about 30 MB)
MAX_POSES_BYTES = 64 << 20


def _line(line: str) -> str:
    from armtwin.text import shown

    return repr(shown(line if len(line) <= 80 else line[:60] + f"... ({len(line)} characters)"))


def read_poses(path: str, robot) -> np.ndarray:
    """Joint states (N, nq) of ``robot`` from a CSV of joint values per line (a header naming
    the robot's joints or ``q1 .. qn``, and ``#`` comments, allowed)."""
    from armtwin.io import read_text_file

    names = tuple(robot.joint_names)
    n = len(names)
    want = ",".join(names)
    text = read_text_file(path, "poses file", limit=MAX_POSES_BYTES)   # missing, a folder, a device: one line
    rows: list[list[float]] = []
    order: list[int] | None = None
    for k, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            if not rows and order is None:                     # the header: the columns by name
                order = _pose_columns(parts, names, f"{path}:{k}")
                continue
            raise ArmtwinError(f"{path}:{k}: expected {n} joint values ({want}); got {_line(line)}") from None
        width = n if order is None else len(parts)
        if len(vals) != width or not np.all(np.isfinite(vals)):
            raise ArmtwinError(f"{path}:{k}: expected {n} finite joint values ({want}); got {_line(line)}")
        rows.append(vals if order is None else [vals[i] for i in order])
    if not rows:
        raise ArmtwinError(f"{path} holds no poses; expected lines of {n} joint values ({want})")
    return np.asarray(rows)


def _pose_columns(header, names, where: str) -> list[int]:
    from armtwin.identify.measurements import joint_columns

    cols = joint_columns(header, names, where)
    return [header.index(c) for c in cols]


def typed_poses(robot, ask=input, out=sys.stderr) -> np.ndarray:
    """Joint states of ``robot`` typed by the operator, one per line; an empty line ends."""
    n = robot.nq
    rows = []
    out.write(f"type poses '{' '.join(robot.joint_names)}' (rad/m), one per line; an empty line ends\n")
    while True:
        try:
            line = ask(f"pose {len(rows) + 1}: ").strip()
        except EOFError:
            break
        if not line:
            break
        try:
            vals = [float(v) for v in line.replace(",", " ").split()]
        except ValueError:
            vals = []
        if len(vals) != n or not np.all(np.isfinite(vals)):
            out.write(f"  expected {n} numbers\n")
            continue
        rows.append(vals)
    if not rows:
        raise ArmtwinError("no poses given; pass --poses FILE or type at least one pose")
    return np.asarray(rows)


def tcp_source_for(spec: str | None, backend_name: str, backend, done: int = 0):
    """The TCP source named ``spec``: ``sim`` (the simulated arm's noisy ground truth; the
    default with the sim backend), ``prompt`` (typed; the default otherwise), ``-`` (lines on
    stdin) or a file of ``x,y,z`` lines (its first ``done`` lines skipped when resuming)."""
    from armtwin.bridge.measuring import prompt_tcp_source, sim_tcp_source, stream_tcp_source

    source = spec or ("sim" if backend_name == "sim" else "prompt")
    if source == "sim":
        if backend_name != "sim":
            raise ArmtwinError("--tcp sim needs --backend sim; use prompt, a file or '-' with real arms")
        return sim_tcp_source(backend)
    if source == "prompt":
        return prompt_tcp_source()
    if source == "-":
        return stream_tcp_source(sys.stdin)
    if not os.path.exists(source):
        raise ArmtwinError(f"TCP source file {source} not found; expected sim, prompt, '-' or a file of x,y,z lines")
    return stream_tcp_source(source, skip=done)      # a folder or device is named as such


def run_campaign(backend, twin, poses, out_csv, *, tcp_source, manual: bool = False, settle_tol=0.005,
                 on_row=None, log=None, table=None, planner: str = "shortest", dwell_s: float = 0.2,
                 feed=None) -> dict:
    """Measure ``poses`` (N, nq) on the arm behind ``backend``, appending to ``out_csv``.

    Every pose is checked against the joint limits first. With a transition ``table`` of
    ``twin`` the arm travels between poses along paths planned through it (collision-checked,
    through the safety layer; every leg is planned before the arm moves, so an unreachable pose
    is an error before anything happens) and rests ``dwell_s`` before each measurement; without
    one it moves on straight joint lines, each checked in the twin (:func:`straight_leg`) before
    the arm moves. ``tcp_source(done) -> source`` makes the TCP source
    once the rows already in the file are known. Returns ``{"done", "new", "total"}`` as
    :func:`~armtwin.bridge.measuring.measure` does. ``feed`` (a
    :class:`~armtwin.bridge.feed.StreamFeed`) gets every cycle of the motions and every row as an
    observation, on the stream's time base.
    """
    from armtwin.bridge.measuring import MeasurementFile

    ps = twin.params
    poses = np.asarray(poses, dtype=float)
    for i, q in enumerate(poses):
        ps.check_q(q, f"pose {i + 1}")
    fresh = not os.path.exists(out_csv) or os.path.getsize(out_csv) == 0
    with MeasurementFile(out_csv, ps.joint_names) as out:    # locked for the run; its rows are the first poses
        try:
            return _campaign(out, backend, twin, poses, out_csv, tcp_source, manual, settle_tol, on_row, log, table,
                             planner, dwell_s, feed)
        except Exception:       # an error (not Ctrl-C: an interrupted run keeps its file as it is)
            if fresh and out.done == 0:        # a failed first run leaves no header-only file behind
                with contextlib.suppress(OSError):
                    os.unlink(out_csv)
            raise


def _campaign(out, backend, twin, poses, out_csv, tcp_source, manual, settle_tol, on_row, log, table, planner,
              dwell_s, feed) -> dict:
    from armtwin.bridge import SafeArm, execute_path
    from armtwin.bridge.measuring import ManualArm, measure, resume_tolerance

    from .travel import path_to_pose

    ps = twin.params
    done = out.check_poses(poses, resume_tolerance(ps, settle_tol))
    if done >= len(poses):
        return {"done": done, "new": 0, "total": done}
    if done and log is not None:
        log(f"continuing {out_csv}: {done} of {len(poses)} poses done")
    source = tcp_source(done)
    hooks = {} if feed is None else {"on_observation": feed.add, "unix_time": feed.unix_time}
    on_state = None if feed is None else feed.on_state
    with backend:
        if manual:
            return measure(ManualArm(backend, ps=ps), poses, out, tcp_source=source, settle_tol=settle_tol,
                           on_row=on_row, **hooks)
        arm = SafeArm(backend, twin, on_state=on_state)
        legs, q = [], arm.read().q
        for i in range(done, len(poses)):
            try:
                legs.append(path_to_pose(table, twin, q, poses[i], planner=planner) if table is not None
                            else straight_leg(twin, q, poses[i]))
            except ArmtwinError as exc:
                raise ArmtwinError(f"pose {i + 1} {np.round(poses[i], 4).tolist()}: {exc}") from None
            q = poses[i]
        new = 0
        for i, leg in zip(range(done, len(poses)), legs):
            execute_path(arm, leg, settle_tol=settle_tol)
            backend.sleep(dwell_s)
            new += measure(arm, poses[: i + 1], out, tcp_source=source, settle_tol=settle_tol,
                           on_row=on_row, **hooks)["new"]
        return {"done": done, "new": new, "total": done + new}


#: rad or m: the straight legs are checked in the twin at least this densely (per joint)
LEG_CHECK_STEP = 0.01


def _line_hits(twin, q_from, q_to) -> np.ndarray:
    """The states along the straight joint line at most :data:`LEG_CHECK_STEP` apart per joint
    that collide in the twin ((K, nq), empty when the line is free)."""
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    n = max(2, int(np.ceil(float(np.abs(q_to - q_from).max()) / LEG_CHECK_STEP)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    Q = np.clip(q_from + t * (q_to - q_from), twin.params.lower, twin.params.upper)
    return Q[twin.check_batch(Q)[0]]


def straight_line_free(twin, q_from, q_to) -> bool:
    """Whether the straight joint line from ``q_from`` to ``q_to`` is free in the twin (checked
    at most :data:`LEG_CHECK_STEP` apart per joint)."""
    return len(_line_hits(twin, q_from, q_to)) == 0


def straight_leg(twin, q_from, q_to) -> np.ndarray:
    """The straight joint-space leg from ``q_from`` to ``q_to`` ``(2, nq)``, or through the home
    pose ``(3, nq)`` where the direct line collides and both lines through home are free (the
    poses suggest-poses gives a URDF robot are reached from home); every line checked in the
    twin first (ArmtwinError naming the colliding pairs)."""
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    hits = _line_hits(twin, q_from, q_to)
    if not len(hits):
        return np.vstack([q_from, q_to])
    home = np.asarray(twin.params.home, dtype=float)
    if straight_line_free(twin, q_from, home) and straight_line_free(twin, home, q_to):
        return np.vstack([q_from, home, q_to])
    pairs = twin.contacts(hits[0])
    raise ArmtwinError(f"the straight joint line from {np.round(q_from, 4).tolist()} collides in the twin "
                       f"({', '.join('-'.join(p) for p in pairs) or 'a contact'}), and so does the way through home; "
                       "expected poses the arm reaches on straight joint lines (suggest-poses picks such poses)")
