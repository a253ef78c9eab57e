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


def read_measurements(path: "str | os.PathLike[str]", robot: Any, *, limits: Any = None) -> Measurements:
    """Read a measurement CSV for ``robot`` (a parameter set or a URDF robot: its joint names
    are the columns; or a robot family).

    ``limits`` is ``(lower, upper)`` (each (n,)) or an object with ``.lower``/``.upper`` (a
    ParameterSet); joint values outside them raise ArmtwinError. Raises ArmtwinError, one line
    naming file, row and column, for: a missing file, an empty file, a missing column, a
    non-numeric / NaN / infinite cell, a row with the wrong number of cells, a non-positive
    sigma, a joint outside the limits, and a file whose rows do not fit ``family``.
    """
    from armtwin.io import MAX_CSV_BYTES, read_text_file

    family = robot if hasattr(robot, "param_names") else getattr(robot, "family", None)
    joint_names = tuple(robot.joint_names)
    n = len(joint_names)
    columns = ",".join(joint_names + TCP_COLUMNS)
    name = os.fspath(path)
    if not os.path.lexists(name):
        raise ArmtwinError(f"{name}: no such measurement file; expected a CSV with header "
                           f"{columns}")
    try:
        # a regular UTF-8 file (a byte-order mark is dropped); a folder or device is named as such
        text = read_text_file(name, "measurement file", limit=MAX_CSV_BYTES)
    except ArmtwinError as exc:
        msg = str(exc)
        hint = f"a UTF-8 CSV with header {columns}"
        raise ArmtwinError(msg.replace("expected a file", f"expected {hint}") if "expected" in msg
                           else f"{msg}; expected {hint}") from None

    lines = text.splitlines()
    declared = None
    header_row = None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = re.match(r"#\s*family\s*[:=]\s*(\S+)", stripped)
            if m:
                declared = (i + 1, m.group(1))
            continue
        header_row = i
        break
    if header_row is None:
        raise ArmtwinError(f"{name}: the file is empty; expected a header row "
                           f"{columns} and at least one data row")
    if declared is not None and family is not None and declared[1] != family.name:
        raise ArmtwinError(
            f"{name}, row {declared[0]}, column 'family': the file declares family "
            f"{declared[1]!r}; expected {family.name!r} for this robot")

    reader = csv.reader(lines[header_row:])
    header = [h.strip() for h in next(reader)]
    hrow = header_row + 1
    seen = set()
    for h in header:
        if h in seen:
            raise ArmtwinError(f"{name}, row {hrow}, column {h!r}: duplicate column; "
                               f"expected each column once")
        seen.add(h)
    jcols = joint_columns(header, joint_names, f"{name}, row {hrow}")
    for col in TCP_COLUMNS:
        if col not in header:
            raise ArmtwinError(
                f"{name}, row {hrow}, column {col!r}: missing column; expected a header with "
                f"{','.join(jcols + TCP_COLUMNS)} (extra columns allowed), got {','.join(header)}")
    sig_present = [c for c in SIGMA_COLUMNS if c in header]
    if sig_present and len(sig_present) != 3:
        missing = [c for c in SIGMA_COLUMNS if c not in header][0]
        raise ArmtwinError(f"{name}, row {hrow}, column {missing!r}: missing column; the "
                           f"standard deviations sx,sy,sz come together")
    wanted = list(jcols + TCP_COLUMNS) + (list(SIGMA_COLUMNS) if sig_present else [])
    index = {c: header.index(c) for c in wanted}
    lim = _limits_of(limits)

    values, rows = [], []
    for offset, cells in enumerate(reader):
        row = hrow + 1 + offset
        if not cells or all(not c.strip() for c in cells):
            continue
        if cells[0].lstrip().startswith("#"):
            continue
        if len(cells) != len(header):
            raise ArmtwinError(
                f"{name}, row {row}, column {header[min(len(cells), len(header) - 1)]!r}: "
                f"the row has {len(cells)} cells; expected {len(header)} (one per header column)")
        vals = []
        for col in wanted:
            cell = cells[index[col]].strip()
            try:
                v = float(cell)
            except ValueError:
                raise ArmtwinError(
                    f"{name}, row {row}, column {col!r}: {cell!r} is not a number; expected "
                    f"a finite decimal value") from None
            if not math.isfinite(v):
                raise ArmtwinError(f"{name}, row {row}, column {col!r}: {cell!r} is not "
                                   f"finite; expected a finite decimal value")
            if col in SIGMA_COLUMNS and v <= 0:
                raise ArmtwinError(f"{name}, row {row}, column {col!r}: standard deviation "
                                   f"{v:g} m; expected a value > 0")
            vals.append(v)
        if lim is not None:
            for j in range(n):
                v = vals[j]
                slack = LIMIT_SLACK * (lim[1][j] - lim[0][j])
                if not (lim[0][j] - slack <= v <= lim[1][j] + slack):
                    u = _unit(robot, j)
                    kind = f"family {family.name}" if family is not None else f"{n} joints"
                    raise ArmtwinError(
                        f"{name}, row {row}, column {jcols[j]!r}: {v:g} {u} is outside the joint "
                        f"limits [{lim[0][j]:g}, {lim[1][j]:g}] {u} of this robot; expected a "
                        f"joint state of this robot ({kind})")
        values.append(vals)
        rows.append(row)
    if not values:
        raise ArmtwinError(f"{name}: the file has a header but no data rows; expected at "
                           f"least one measured pose")
    arr = np.asarray(values, dtype=float)
    q, tcp = arr[:, :n].copy(), arr[:, n:n + 3].copy()
    sigma = arr[:, n + 3:n + 6].copy() if sig_present else None
    if family is not None:
        _check_family(name, family, q, tcp, rows)
    return Measurements(q=q, tcp=tcp, sigma=sigma, path=name, rows=tuple(rows), columns=jcols)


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
