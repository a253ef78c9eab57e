"""Reading measurement CSV files (docs/kinematics.md, "Measurement files").

Format: a header naming the robot's joints and ``x,y,z`` (any order; extra columns such as ``t``
are ignored), one row per measured pose: joint values (rad; m for a prismatic joint) and the TCP
in metres in the base frame. The joint columns are the robot's joint names
(``joint1,joint2,joint3,x,y,z`` for the built-in robots; a URDF robot's own names); the older
columns ``q1 .. qn`` (joints base to tip) still read. Optional ``sx,sy,sz`` columns give per-axis
standard deviations (m); they come as a set of three. Lines starting with ``#`` are comments; a
comment ``# family: rrr`` declares the robot family and is checked.

Every problem raises one ArmtwinError line naming the file, the row (the 1-based line number
in the file, the header being row 1 when there are no comments) and the column.
A joint value outside the robot's limits is an **error** (not a warning): such a row was taken
on another robot, with another joint mapping, or is corrupt. Feedback noise at a limit is
allowed for: a value up to ``LIMIT_SLACK`` (1 % of the joint's range) past a limit is accepted.
"""
from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass

from typing import Any, Sequence

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.values import MAX_DISTANCE_M

__all__ = ["Measurements", "SIGMA_COLUMNS", "TCP_COLUMNS", "joint_columns", "legacy_columns", "read_measurements"]

TCP_COLUMNS = ("x", "y", "z")
SIGMA_COLUMNS = ("sx", "sy", "sz")


def legacy_columns(n: int) -> tuple[str, ...]:
    """The older joint columns ``q1 .. qn``."""
    return tuple(f"q{j + 1}" for j in range(n))


def joint_columns(header: Sequence[str], joint_names: Sequence[str], where: str) -> tuple[str, ...]:
    """The joint columns of a file with ``header``: the robot's joint names, else the older
    ``q1 .. qn``; ArmtwinError naming the first missing column otherwise."""
    names = tuple(joint_names)
    for cols in (names, legacy_columns(len(names))):
        if all(c in header for c in cols):
            return cols
    missing = next(c for c in names if c not in header)
    raise ArmtwinError(f"{where}, column {missing!r}: missing column; expected a header with "
                       f"{','.join(names + TCP_COLUMNS)} (or the older {','.join(legacy_columns(len(names)) + TCP_COLUMNS)}; "
                       f"extra columns allowed), got {','.join(header)[:200]}")

# Rows of a file must agree on the family's pose-independent quantity (rrr: o1, rrp: l4)
# to within this (m); a larger spread means the file was taken on another kind of robot.
FAMILY_CHECK_TOLERANCE_M = 0.02


@dataclass(frozen=True)
class Measurements:
    """Measured poses: ``q`` (N, n) joints, ``tcp`` (N, 3) base2tcp positions (m),
    ``sigma`` (N, 3) per-axis standard deviations (m) or None, ``path`` the file read,
    ``rows`` (N,) the file row (line number) of each pose, ``columns`` the joint columns read."""

    q: np.ndarray
    tcp: np.ndarray
    sigma: np.ndarray | None
    path: str
    rows: tuple[int, ...] = ()
    columns: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.q.shape[0])


#: how far past a joint limit (fraction of the joint's range) a measured value may read
LIMIT_SLACK = 0.01


def _limits_of(limits):
    if limits is None:
        return None
    if hasattr(limits, "lower") and hasattr(limits, "upper"):
        return np.asarray(limits.lower, float), np.asarray(limits.upper, float)
    lower, upper = limits
    return np.asarray(lower, float), np.asarray(upper, float)


def _unit(robot, j: int) -> str:
    types = getattr(robot, "joint_types", ())
    return "m" if j < len(types) and types[j] == "prismatic" else "rad"


#: the longest line a measurement file may hold (a row of numbers is about 150 characters)
MAX_LINE_CHARS = 65_536
#: rows parsed at once (numpy's C parser on a chunk; a bad chunk is read again row by row for the message)
CHUNK_ROWS = 16_384
#: m: the smallest and largest standard deviation a measurement may carry (below a nanometre the
#: weights overflow the fit; a metre is no measurement)
SIGMA_RANGE_M = (1e-9, 1.0)


def _cell_text(cell: str) -> str:
    return repr(cell) if len(cell) <= 40 else repr(cell[:20] + "...") + f" ({len(cell)} characters)"


class _Reader:
    """The checks of one measurement file, row by row (the precise messages) or a chunk at once.
    ``wanted``: the joint columns (``n`` of them, base to tip), x,y,z, then sx,sy,sz if present."""

    def __init__(self, name, robot, family, header, wanted, n, sig_present, lim):
        self.name, self.robot, self.family, self.header = name, robot, family, header
        self.wanted, self.n, self.sig_present, self.lim = wanted, n, sig_present, lim
        self.index = [header.index(c) for c in wanted]

    def row_values(self, row: int, cells: list[str]) -> list[float]:
        name, header, n = self.name, self.header, self.n
        if len(cells) != len(header):
            raise ArmtwinError(
                f"{name}, row {row}, column {header[min(len(cells), len(header) - 1)]!r}: "
                f"the row has {len(cells)} cells; expected {len(header)} (one per header column)")
        vals = []
        for col, i in zip(self.wanted, self.index):
            cell = cells[i].strip()
            try:
                v = float(cell)
            except ValueError:
                raise ArmtwinError(
                    f"{name}, row {row}, column {col!r}: {_cell_text(cell)} is not a number; expected "
                    f"a finite decimal value") from None
            if not math.isfinite(v):
                raise ArmtwinError(f"{name}, row {row}, column {col!r}: {_cell_text(cell)} is not "
                                   f"finite; expected a finite decimal value")
            if col in SIGMA_COLUMNS and not SIGMA_RANGE_M[0] <= v <= SIGMA_RANGE_M[1]:
                raise ArmtwinError(f"{name}, row {row}, column {col!r}: standard deviation "
                                   f"{v:g} m; expected a value in {SIGMA_RANGE_M[0]:g}..{SIGMA_RANGE_M[1]:g} m")
            if col in TCP_COLUMNS and not abs(v) <= MAX_DISTANCE_M:
                raise ArmtwinError(f"{name}, row {row}, column {col!r}: {v:g} m is implausible for a TCP "
                                   f"position; expected at most {MAX_DISTANCE_M:g} m from the base")
            vals.append(v)
        lim = self.lim
        if lim is not None:
            for j in range(n):
                v = vals[j]
                slack = LIMIT_SLACK * (lim[1][j] - lim[0][j])
                if not (lim[0][j] - slack <= v <= lim[1][j] + slack):
                    u = _unit(self.robot, j)
                    kind = f"family {self.family.name}" if self.family is not None else f"{n} joints"
                    raise ArmtwinError(
                        f"{name}, row {row}, column {self.wanted[j]!r}: {v:g} {u} is outside the joint "
                        f"limits [{lim[0][j]:g}, {lim[1][j]:g}] {u} of this robot; expected a "
                        f"joint state of this robot ({kind})")
        return vals

    def slow(self, rows: list[int], lines: list[str]) -> np.ndarray:
        out = np.empty((len(lines), len(self.wanted)))
        for k, (row, line) in enumerate(zip(rows, lines)):
            try:
                cells = next(csv.reader([line]))
            except csv.Error as exc:
                raise ArmtwinError(f"{self.name}, row {row}: not a CSV row ({exc}); expected numbers separated "
                                   "by commas") from None
            out[k] = self.row_values(row, cells)
        return out

    def fast(self, lines: list[str]) -> np.ndarray | None:
        """The chunk's values, or None when any check fails (the slow path then names it)."""
        n = self.n
        if any('"' in line for line in lines):
            return None
        if any(line.count(",") != len(self.header) - 1 for line in lines):
            return None
        try:
            arr = np.loadtxt(lines, delimiter=",", usecols=self.index, ndmin=2, dtype=np.float64, comments=None)
        except ValueError:
            return None
        if arr.shape != (len(lines), len(self.wanted)) or not np.all(np.isfinite(arr)):
            return None
        if np.any(np.abs(arr[:, n:n + 3]) > MAX_DISTANCE_M):
            return None
        sig = arr[:, n + 3:n + 6]
        if self.sig_present and (np.any(sig < SIGMA_RANGE_M[0]) or np.any(sig > SIGMA_RANGE_M[1])):
            return None
        if self.lim is not None:
            lower, upper = self.lim
            slack = LIMIT_SLACK * (upper - lower)
            if np.any(arr[:, :n] < lower - slack) or np.any(arr[:, :n] > upper + slack):
                return None
        return arr


def _numbered_lines(f, name, columns: str):
    """``(line number, line)`` of a text file, each line at most :data:`MAX_LINE_CHARS` long."""
    number = 0
    while True:
        try:
            line = f.readline(MAX_LINE_CHARS + 1)
        except UnicodeDecodeError as exc:
            raise ArmtwinError(f"measurement file {name} is not UTF-8 text ({exc.reason} after row {number}); "
                               f"expected a UTF-8 CSV with header {columns}") from None
        if not line:
            return
        number += 1
        if len(line) > MAX_LINE_CHARS and not line.endswith("\n"):
            raise ArmtwinError(f"{name}, row {number}: the row is longer than {MAX_LINE_CHARS} characters; expected "
                               f"rows of numbers ({columns}, ...)")
        yield number, line.rstrip("\r\n")


def read_measurements(path: "str | os.PathLike[str]", robot: Any, *, limits: Any = None) -> Measurements:
    """Read a measurement CSV for ``robot`` (a parameter set or a URDF robot: its joint names
    are the columns; or a robot family).

    ``limits`` is ``(lower, upper)`` (each (n,)) or an object with ``.lower``/``.upper`` (a
    ParameterSet); joint values outside them raise ArmtwinError. Raises ArmtwinError, one line
    naming file, row and column, for: a missing file, an empty file, a missing column, a
    non-numeric / NaN / infinite cell, a row with the wrong number of cells, a line longer than
    :data:`MAX_LINE_CHARS`, a sigma outside :data:`SIGMA_RANGE_M`, a TCP farther than
    :data:`~armtwin.values.MAX_DISTANCE_M`, a joint outside the limits, and a file whose rows do
    not fit the robot's family. The file is streamed in chunks: its memory is that of the arrays
    it gives (a few tens of bytes per row), not of its text.
    """
    from pathlib import Path

    from armtwin.io import MAX_CSV_BYTES, check_regular_file

    family = robot if hasattr(robot, "param_names") else getattr(robot, "family", None)
    joint_names = tuple(robot.joint_names)
    columns = ",".join(joint_names + TCP_COLUMNS)
    name = os.fspath(path)
    if not os.path.lexists(name):
        raise ArmtwinError(f"{name}: no such measurement file; expected a CSV with header {columns}")
    hint = f"a UTF-8 CSV with header {columns}"
    try:
        # a regular file of at most MAX_CSV_BYTES; a folder or device is named as such
        check_regular_file(Path(name), "measurement file", MAX_CSV_BYTES)
        f = open(name, encoding="utf-8-sig", newline="")
    except ArmtwinError as exc:
        msg = str(exc)
        raise ArmtwinError(msg.replace("expected a file", f"expected {hint}") if "expected" in msg
                           else f"{msg}; expected {hint}") from None
    except OSError as exc:
        raise ArmtwinError(f"cannot read measurement file {name}: {exc.strerror or exc}") from None
    with f:
        return _read(name, robot, family, joint_names, _limits_of(limits), _numbered_lines(f, name, columns))


def _read(name, robot, family, joint_names, lim, lines) -> Measurements:
    n = len(joint_names)
    columns = ",".join(joint_names + TCP_COLUMNS)
    declared = None
    header_line = None
    hrow = 0
    for number, line in lines:
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = re.match(r"#\s*family\s*[:=]\s*(\S+)", stripped)
            if m:
                declared = (number, m.group(1))
            continue
        header_line, hrow = line, number
        break
    if header_line is None:
        raise ArmtwinError(f"{name}: the file is empty; expected a header row "
                           f"{columns} and at least one data row")
    if declared is not None and family is not None and declared[1] != family.name:
        raise ArmtwinError(
            f"{name}, row {declared[0]}, column 'family': the file declares family "
            f"{declared[1][:40]!r}; expected {family.name!r} for this robot")
    try:
        header = [h.strip() for h in next(csv.reader([header_line]))]
    except csv.Error as exc:
        raise ArmtwinError(f"{name}, row {hrow}: the header is not a CSV row ({exc})") from None
    seen = set()
    for h in header:
        if h in seen:
            raise ArmtwinError(f"{name}, row {hrow}, column {_cell_text(h)}: duplicate column; "
                               f"expected each column once")
        seen.add(h)
    jcols = joint_columns(header, joint_names, f"{name}, row {hrow}")
    for col in TCP_COLUMNS:
        if col not in header:
            raise ArmtwinError(
                f"{name}, row {hrow}, column {col!r}: missing column; expected a header with "
                f"{','.join(jcols + TCP_COLUMNS)} (extra columns allowed), got {','.join(header)[:200]}")
    sig_present = [c for c in SIGMA_COLUMNS if c in header]
    if sig_present and len(sig_present) != 3:
        missing = [c for c in SIGMA_COLUMNS if c not in header][0]
        raise ArmtwinError(f"{name}, row {hrow}, column {missing!r}: missing column; the "
                           f"standard deviations sx,sy,sz come together")
    wanted = list(jcols + TCP_COLUMNS) + (list(SIGMA_COLUMNS) if sig_present else [])
    reader = _Reader(name, robot, family, header, wanted, n, bool(sig_present), lim)

    parts: list[np.ndarray] = []
    row_parts: list[np.ndarray] = []
    chunk_rows: list[int] = []
    chunk: list[str] = []

    def flush():
        if not chunk:
            return
        arr = reader.fast(chunk)
        parts.append(arr if arr is not None else reader.slow(chunk_rows, chunk))
        row_parts.append(np.asarray(chunk_rows, dtype=np.int64))
        chunk.clear()
        chunk_rows.clear()

    for number, line in lines:
        stripped = line.strip()
        if not stripped or stripped.startswith("#") or not stripped.strip(","):
            continue                    # blank lines, comments and rows of empty cells are not rows
        chunk.append(line)
        chunk_rows.append(number)
        if len(chunk) >= CHUNK_ROWS:
            flush()
    flush()
    if not parts:
        raise ArmtwinError(f"{name}: the file has a header but no data rows; expected at "
                           f"least one measured pose")
    arr = np.concatenate(parts) if len(parts) > 1 else parts[0]
    parts.clear()
    rows = tuple(np.concatenate(row_parts).tolist())
    q, tcp = arr[:, :n], arr[:, n:n + 3]               # views of one array: no copy
    sigma = arr[:, n + 3:n + 6] if sig_present else None
    if family is not None:
        _check_family(name, family, q, tcp, rows)
    return Measurements(q=q, tcp=tcp, sigma=sigma, path=name, rows=rows, columns=jcols)


def _check_family(name, family, q, tcp, rows) -> None:
    """Rows must agree on the family's pose-independent quantity (rrr: o1; rrp: l4).

    A file taken on a robot of the other family (or with its columns mixed up) does not.
    """
    if len(q) < 2:
        return
    inv_def = getattr(family, "invariant", None)
    if inv_def is None:
        return
    inv = np.asarray(inv_def.fn(q, tcp), dtype=float)
    what, cols = inv_def.what, inv_def.column
    ref = float(np.median(inv))
    dev = np.abs(inv - ref)
    worst = int(np.argmax(dev))
    if dev[worst] > FAMILY_CHECK_TOLERANCE_M:
        raise ArmtwinError(
            f"{name}, row {rows[worst]}, column {cols!r}: this row gives {what} = "
            f"{inv[worst]:.4f} m but the file's median is {ref:.4f} m (more than "
            f"{FAMILY_CHECK_TOLERANCE_M} m apart); expected measurements of a {family.name} "
            f"robot — is the file for the other family or are columns swapped?")
