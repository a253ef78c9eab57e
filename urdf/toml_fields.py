"""Reading and writing the fields of armtwin's TOML files: each reader names the field and what
was expected when a value is wrong; each writer gives text that reads back unchanged."""

from __future__ import annotations

import math

import numpy as np

from armtwin.errors import ArmtwinError


def need_keys(table: dict, allowed: set, required: set, where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ArmtwinError(f"{where}: unknown key {unknown[0]!r}; expected {', '.join(sorted(allowed))}")
    missing = [k for k in sorted(required) if k not in table]
    if missing:
        raise ArmtwinError(f"{where}: missing key {missing[0]!r}; expected {', '.join(sorted(required))}")


def need_table(value, where: str) -> None:
    if not isinstance(value, dict):
        raise ArmtwinError(f"{where} must be a table; got {type(value).__name__}")


def read_str(value, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise ArmtwinError(f"{where} must be a non-empty string; got {value!r}")
    return value


def read_text(value, where: str) -> str:
    if not isinstance(value, str):
        raise ArmtwinError(f"{where} must be a string; got {value!r}")
    return value


def read_float(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ArmtwinError(f"{where} must be a number; got {value!r}")
    try:
        value = float(value)
    except OverflowError:            # an integer of hundreds of digits
        raise ArmtwinError(f"{where} must be a finite number; got an integer of {len(str(abs(value)))} digits") from None
    if not math.isfinite(value):
        raise ArmtwinError(f"{where} must be finite; got {value}")
    return value


def read_vec(value, n: int, where: str) -> np.ndarray:
    if not isinstance(value, (list, tuple, np.ndarray)) or len(value) != n:
        raise ArmtwinError(f"{where} must be a list of {n} numbers; got {value!r}")
    return np.array([read_float(v, where) for v in value], dtype=float)


_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def toml_str(s: str) -> str:
    """``s`` as a TOML basic string: backslash, quote and every control character escaped, so that
    any string (newlines, quotes, ``<``, ``--``, unicode) reads back unchanged."""
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_num(x) -> str:
    return repr(float(x))


def toml_list(values) -> str:
    return "[" + ", ".join(toml_num(v) for v in np.asarray(values, dtype=float)) + "]"
