"""A measurement campaign: the poses to visit, where the TCP positions come from, and the run
that moves the arm through the safety layer — between poses along paths planned through the
twin's transition table (:mod:`armtwin.workflows.travel`) — or asks the operator to move it,
and appends one row per pose to a resumable CSV (:func:`armtwin.bridge.measuring.measure`).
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


def read_poses(path: str) -> np.ndarray:
    """Joint states (N, 3) from a CSV of ``q1,q2,q3`` lines (a header and ``#`` comments allowed)."""
    from armtwin.io import read_text_file

    text = read_text_file(path, "poses file", limit=MAX_POSES_BYTES)   # missing, a folder, a device: one line
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        try:
            vals = [float(v) for v in parts[:3]]
        except ValueError:
            if not rows:
                continue          # header
            raise ArmtwinError(f"{path}:{n}: expected q1,q2,q3 numbers; got {_line(line)}") from None
        if len(vals) != 3 or not np.all(np.isfinite(vals)):
            raise ArmtwinError(f"{path}:{n}: expected three finite joint values; got {_line(line)}")
        rows.append(vals)
    if not rows:
        raise ArmtwinError(f"{path} holds no poses; expected lines q1,q2,q3")
    return np.asarray(rows)


def typed_poses(ask=input, out=sys.stderr) -> np.ndarray:
    """Joint states typed by the operator, one ``q1 q2 q3`` per line; an empty line ends."""
    rows = []
    out.write("type poses 'q1 q2 q3' (rad/m), one per line; an empty line ends\n")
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
        if len(vals) != 3 or not np.all(np.isfinite(vals)):
            out.write("  expected three numbers\n")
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
    """Measure ``poses`` (N, 3) on the arm behind ``backend``, appending to ``out_csv``.

    Every pose is checked against the joint limits first. With a transition ``table`` of
    ``twin`` the arm travels between poses along paths planned through it (collision-checked,
    through the safety layer; every leg is planned before the arm moves, so an unreachable pose
    is an error before anything happens) and rests ``dwell_s`` before each measurement; without
    one it moves in a straight joint line. ``tcp_source(done) -> source`` makes the TCP source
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
    with MeasurementFile(out_csv) as out:      # locked for the run; its rows are the first poses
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
        if manual or table is None:
            arm = ManualArm(backend) if manual else SafeArm(backend, twin, on_state=on_state)
            return measure(arm, poses, out, tcp_source=source, settle_tol=settle_tol, on_row=on_row, **hooks)
        arm = SafeArm(backend, twin, on_state=on_state)
        legs, q = [], arm.read().q
        for i in range(done, len(poses)):
            try:
                legs.append(path_to_pose(table, twin, q, poses[i], planner=planner))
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
