"""Measurement capture for identification: move to each pose, wait until settled, read the
joints, take the TCP position from a source, append one row ``<joint names>,x,y,z,t``
(docs/kinematics.md's measurement format, the columns named by the robot's joints; ``t`` is Unix
time) - flushed and fsynced per row, resumable (files with the older ``q1..qn`` columns too).

The output is held by :class:`MeasurementFile` for the whole run: an exclusive lock
(``fcntl.flock``) keeps a second run off the file (it is told the pid that holds it), and
resuming checks that the rows already there were measured at the first poses of the list
(comment lines ``# ...`` and blank lines are not rows).
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import fcntl
import math
import os
import sys
import time

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError
from armtwin.text import shown
from armtwin.values import vec3

#: the columns after the joints of a measurement row
MEASURE_TAIL = ("x", "y", "z", "t")
#: the longest line a TCP source may send (x,y,z is a few tens of characters)
MAX_TCP_LINE = 4096


def measure_columns(joint_names: Sequence[str]) -> tuple[str, ...]:
    """The header of a measurement file for a robot with ``joint_names``."""
    return (*joint_names, *MEASURE_TAIL)


def _xyz(values, what: str) -> np.ndarray:
    return vec3(values, what)


def _split(line: str) -> list[str]:
    return line.replace(",", " ").split()


def sim_tcp_source(sim_backend: Any) -> Callable[[np.ndarray | None], np.ndarray]:
    """The simulated arm's noisy ground truth (:meth:`SimBackend.measure_tcp`)."""
    return lambda q_measured: sim_backend.measure_tcp()


def prompt_tcp_source(ask: Callable[[str], str] = input, out: Any = sys.stderr, attempts: int = 3) -> Callable[[np.ndarray | None], np.ndarray]:
    """Ask the operator to type the measured TCP (``x y z`` in metres) for each pose."""

    def source(q_measured):
        for _ in range(attempts):
            try:
                text = ask(f"TCP x y z [m] at q=({', '.join(f'{v:.4f}' for v in q_measured)}): ")
            except EOFError:
                raise ArmtwinError("input ended before the TCP was typed; expected 'x y z' in metres") from None
            try:
                return _xyz(_split(text), "typed TCP")
            except ArmtwinError as exc:
                print(f"  {exc}", file=out)
        raise ArmtwinError(f"no valid TCP typed in {attempts} attempts; expected 'x y z' in metres")

    return source


def stream_tcp_source(stream: Any, skip: int = 0) -> Callable[[np.ndarray | None], np.ndarray]:
    """Read one ``x,y,z`` (or ``x y z``) line per pose from a file path or an open text stream
    (a tracker piping lines); blank lines and ``#`` comments are skipped, and so is a header
    line that is not numeric. ``skip`` data lines are consumed first (resuming)."""
    if isinstance(stream, (str, os.PathLike)):
        from pathlib import Path

        from armtwin.io import MAX_CSV_BYTES, check_regular_file

        check_regular_file(Path(stream), "TCP source file", limit=MAX_CSV_BYTES)
        f = open(stream, encoding="utf-8-sig")
    else:
        f = stream
    state = {"n": 0}

    def next_xyz():
        while True:
            line = f.readline(MAX_TCP_LINE + 1)
            if len(line) > MAX_TCP_LINE:
                raise ArmtwinError(f"TCP line {state['n'] + 1} is longer than {MAX_TCP_LINE} characters; expected "
                                   "one x,y,z line per pose")
            if not line:
                raise ArmtwinError(f"the TCP stream ended after {state['n']} points; expected one "
                                   "x,y,z line per pose")
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = _split(line)
            if state["n"] == 0 and parts and not _is_number(parts[0]):
                continue                       # a header such as x,y,z
            state["n"] += 1
            return _xyz(parts, f"TCP line {state['n']}")

    for _ in range(skip):
        next_xyz()
    return lambda q_measured: next_xyz()


def _is_number(s: str) -> bool:
    try:
        return math.isfinite(float(s))
    except ValueError:
        return False


def _data_lines(text: str) -> tuple[str | None, list[str]]:
    """The header line and the data lines of a measurement CSV (comments and blank lines skipped)."""
    header, rows = None, []
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if header is None:
            header = stripped
        else:
            rows.append(stripped)
    return header, rows


def _short(line: str) -> str:
    """``line`` for a message: escaped, at most 80 characters shown."""
    return repr(shown(line if len(line) <= 80 else line[:60] + f"... ({len(line)} characters)"))


def _check_text(path: str, text: str, joint_names) -> list[str]:
    """The data rows of an existing measurement file, after checking its header (the robot's
    joint names, or the older q1..qn, then x,y,z) and last line."""
    header, rows = _data_lines(text.lstrip("\ufeff"))
    if header is None:
        return []
    columns = list(measure_columns(joint_names))
    legacy = [*(f"q{j + 1}" for j in range(len(joint_names))), *MEASURE_TAIL]
    if [h.strip() for h in header.split(",")] not in (columns, legacy):
        raise ArmtwinError(f"{path} exists but its header is {_short(header)}; measure appends rows "
                           f"{shown(','.join(columns))}: expected a file with exactly that header to continue "
                           "(choose another -o file)")
    if not text.endswith("\n"):
        raise ArmtwinError(f"{path}: the last row is incomplete ({_short(text.splitlines()[-1])}); fix or remove that "
                           "line and run again to continue")
    for i, row in enumerate(rows):
        if len(row.split(",")) != len(columns):
            raise ArmtwinError(f"{path}: row {i + 1} ({_short(row)}) has {len(row.split(','))} cells; expected "
                               f"{len(columns)} ({shown(','.join(columns))}) to continue the file "
                               "(choose another -o file)")
    return rows


def measurement_progress(out_csv: Any, joint_names: Sequence[str]) -> int:
    """Rows already in ``out_csv`` (0 if it does not exist); checks its header and that the
    last row is complete. Comment and blank lines are not rows."""
    path = str(out_csv)
    if not os.path.exists(path) or os.path.getsize(path) == 0:
        return 0
    from armtwin.io import MAX_CSV_BYTES, read_text_file

    return len(_check_text(path, read_text_file(path, "measurement file", limit=MAX_CSV_BYTES), joint_names))


def _lock_holder(fd: int) -> int | None:
    """The pid holding a lock on the file open as ``fd`` (from /proc/locks), if it can be told."""
    try:
        st = os.fstat(fd)
        with open("/proc/locks", encoding="ascii", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    want = (os.major(st.st_dev), os.minor(st.st_dev), st.st_ino)
    for line in lines:
        parts = line.split()
        if "->" in parts:                   # a waiter, not a holder
            continue
        try:
            pid, dev = int(parts[4]), parts[5].split(":")
            key = (int(dev[0], 16), int(dev[1], 16), int(dev[2]))
        except (IndexError, ValueError):
            continue
        if key == want and pid != os.getpid():
            return pid
    return None


class MeasurementFile:
    """A measurement CSV open for one run: locked exclusively, its rows read and checked, rows
    appended with flush and fsync. Use as a context manager (closing releases the lock).

    A second run on the same file (another process) raises ArmtwinError naming the holder's
    pid. A new or empty file gets the header: ``joint_names`` (the robot's, base to tip), then
    ``x,y,z,t``.
    """

    def __init__(self, path: Any, joint_names: Sequence[str]):
        self.path = str(path)
        self.joint_names = tuple(joint_names)
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o666)
        except IsADirectoryError:
            raise ArmtwinError(f"{self.path} is a directory; expected a measurement CSV file") from None
        except OSError as exc:
            raise ArmtwinError(f"cannot open measurement file {self.path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _lock_holder(fd)
            os.close(fd)
            who = f"process {holder}" if holder else "another process"
            raise ArmtwinError(f"{self.path} is being written by {who} (an armtwin measure holds its lock); "
                               "expected one run per file: wait for it to finish or choose another -o file") from None
        self._f = os.fdopen(fd, "a+", encoding="utf-8", newline="")
        try:
            self._f.seek(0)
            try:
                text = self._f.read()
            except UnicodeDecodeError as exc:
                raise ArmtwinError(f"{self.path} is not UTF-8 text ({exc.reason} at byte {exc.start}); expected "
                                   "a measurement CSV") from None
            rows = _check_text(self.path, text, self.joint_names)
            if _data_lines(text.lstrip("\ufeff"))[0] is None:
                self._f.write(",".join(measure_columns(self.joint_names)) + "\n")
                self._sync()
            self.q_done = self._joint_values(rows)
        except BaseException:
            self._f.close()
            raise

    def _joint_values(self, rows: list[str]) -> np.ndarray:
        n = len(self.joint_names)
        out = np.empty((len(rows), n))
        for i, row in enumerate(rows):
            cells = row.split(",")
            try:
                if len(cells) < n:
                    raise ValueError
                out[i] = [float(c) for c in cells[:n]]
            except ValueError:
                raise ArmtwinError(f"{self.path}: row {i + 1} ({row[:200]!r}) does not start with {n} joint values; "
                                   f"expected {','.join(measure_columns(self.joint_names))} rows") from None
        return out

    @property
    def done(self) -> int:
        """Rows already measured."""
        return len(self.q_done)

    def check_poses(self, poses: ArrayLike, tol: ArrayLike) -> int:
        """Check that the rows already there were measured at the first poses of ``poses`` (within
        ``tol`` per joint); returns how many are done."""
        poses = np.asarray(poses, dtype=float)
        if self.done > len(poses):
            raise ArmtwinError(f"{self.path} already holds {self.done} rows but the pose list has {len(poses)}; "
                               "expected the pose list the file was started with (or another -o file)")
        tol = np.broadcast_to(np.asarray(tol, dtype=float), (len(self.joint_names),))
        for i, q in enumerate(self.q_done):
            if np.any(np.abs(q - poses[i]) > tol):
                raise ArmtwinError(
                    f"{self.path}: row {i + 1} was measured at q=({', '.join(f'{v:.4f}' for v in q)}) but pose "
                    f"{i + 1} of the list is ({', '.join(f'{v:.4f}' for v in poses[i])}); expected the pose list "
                    "the file was started with (or another -o file)")
        return self.done

    def append(self, values: Sequence[float]) -> None:
        """One row (the joints, ``x,y,z,t``), flushed and fsynced; it counts as done from now on."""
        n = len(self.joint_names)
        if len(values) != n + len(MEASURE_TAIL):
            raise ArmtwinError(f"a measurement row has {n} joint values and x, y, z, t; got {len(values)} values")
        self._f.write(",".join(repr(float(v)) for v in values) + "\n")
        self._sync()
        self.q_done = np.vstack([self.q_done, np.asarray(values[:n], dtype=float)[None]])

    def _sync(self) -> None:
        try:
            self._f.flush()
            os.fsync(self._f.fileno())
        except OSError as exc:
            raise ArmtwinError(f"writing measurement file {self.path} failed ({exc.strerror or exc}); the rows "
                               "before this one are complete") from None

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def resume_tolerance(ps: Any, settle_tol: float) -> np.ndarray:
    """How far (per joint) a row already measured may lie from its pose: 5 % of the joint's range
    or five settling tolerances, whichever is larger (a hand-placed arm lands near, not on, it)."""
    span = np.asarray(ps.upper, dtype=float) - np.asarray(ps.lower, dtype=float)
    return np.maximum(0.05 * span, 5.0 * float(np.max(settle_tol)))


class ManualArm:
    """For arms moved by hand: asks the operator to move to each pose, then reads the joints
    (``ps``: the robot, whose joints name the file's columns)."""

    def __init__(self, backend: Any, ask: Callable[[str], str] = input, out: Any = sys.stderr, ps: Any = None):
        self.backend = backend
        self.ps = ps
        self.ask = ask
        self.out = out
        self.period = 0.01
        if not getattr(backend, "connected", True):
            backend.connect()

    def move_to(self, q: Sequence[float] | np.ndarray, *, settle_tol: ArrayLike | None = None, timeout_s: float | None = None) -> Any:
        try:
            self.ask(f"move the arm to q=({', '.join(f'{v:.4f}' for v in q)}) and press Enter ")
        except EOFError:
            raise ArmtwinError("input ended; expected Enter once the arm is at the pose") from None
        return self.read()

    def read(self) -> Any:
        for _ in range(50):
            state = self.backend.read()
            if state.valid:
                return state
            self.backend.sleep(0.01)
        raise ArmtwinError("no valid joint feedback from the arm; check the connection")


def measure(arm: Any, poses_q: ArrayLike, out_csv: Any, *, tcp_source: Callable[[np.ndarray], ArrayLike],
            settle_tol: "float | np.ndarray" = 0.005, timeout_s: float | None = None, average: int = 5,
            on_row: Callable[..., Any] | None = None, on_observation: Callable[..., Any] | None = None,
            unix_time: Callable[[], float] | None = None) -> dict:
    """Measure ``poses_q`` (N, n) with ``arm`` (a :class:`SafeArm` or :class:`ManualArm`),
    appending rows to ``out_csv`` (a path, or a :class:`MeasurementFile` the caller holds). An
    existing file is continued: its rows must be the first poses done (see
    :meth:`MeasurementFile.check_poses`). ``average`` valid joint reads after settling are
    averaged. Returns ``{"done": rows already there, "new": rows written, "total": ...}``.
    ``on_observation(obs)`` gets each row as an :class:`~armtwin.bridge.stream.Observation` (in
    memory, for the stream and identification); ``unix_time()`` gives the row's ``t`` (default the
    wall clock; a stream's :meth:`~armtwin.bridge.feed.StreamFeed.unix_time` keeps one time base)."""
    poses = np.asarray(poses_q, dtype=float)
    ps = getattr(arm, "ps", None)
    n = ps.nq if ps is not None else (poses.shape[1] if poses.ndim == 2 else 0)
    if poses.ndim != 2 or poses.shape[1] != n or len(poses) == 0:
        raise ArmtwinError(f"poses must have shape (N, {n}) with N >= 1; got {poses.shape}")
    if isinstance(out_csv, MeasurementFile):
        return _measure_into(arm, poses, out_csv, tcp_source, settle_tol, timeout_s, average, on_row, on_observation,
                             unix_time)
    names = ps.joint_names if ps is not None else tuple(f"q{j + 1}" for j in range(n))
    with MeasurementFile(out_csv, names) as mf:
        return _measure_into(arm, poses, mf, tcp_source, settle_tol, timeout_s, average, on_row, on_observation,
                             unix_time)


def _measure_into(arm, poses, mf: MeasurementFile, tcp_source, settle_tol, timeout_s, average, on_row,
                  on_observation=None, unix_time=None) -> dict:
    ps = getattr(arm, "ps", None)
    tol = resume_tolerance(ps, settle_tol) if ps is not None else \
        np.full(poses.shape[1], max(0.05, 5.0 * float(np.max(settle_tol))))
    done = mf.check_poses(poses, tol)
    new = 0
    for i in range(done, len(poses)):
        state = arm.move_to(poses[i], settle_tol=settle_tol, timeout_s=timeout_s)
        qs = [state.q]
        while len(qs) < average:
            arm.backend.sleep(getattr(arm, "period", 0.01))
            s = arm.read()
            if s.valid:
                qs.append(s.q)
        q = np.mean(qs, axis=0)
        xyz = _xyz(tcp_source(q), f"TCP source at pose {i + 1}")
        t = float(unix_time() if unix_time is not None else time.time())
        mf.append([*q, *xyz, t])
        new += 1
        if on_row is not None:
            on_row(i, q, xyz)
        if on_observation is not None:
            from .stream import Observation

            names = tuple(ps.joint_names) if ps is not None else mf.joint_names
            on_observation(Observation(t=t, joint_names=names, q=np.asarray(q, dtype=float), tcp=xyz, index=i))
    return {"done": done, "new": new, "total": done + new}
