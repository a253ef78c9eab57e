"""Numbers from users, checked once: finite scalars and three-vectors, and how vectors print.

Every command-line option, file cell, network value and API argument that must be a finite
number (or three of them) goes through these helpers, so the message is always the same shape:
what was wrong, and what was expected.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ArmtwinError


#: m: the largest coordinate or distance armtwin takes from a user (a goal point, a tolerance, a
#: measured TCP); anything farther from a small arm's base is a typo or a unit mix-up
MAX_DISTANCE_M = 100.0


def shown_number(value: Any) -> str:
    """``repr(value)``, shortened: a number of hundreds of digits prints as its digit count."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}... ({len(text)} characters)"


def finite(value: Any, what: str, *, positive: bool = False, nonnegative: bool = False,
           limit: float | None = None) -> float:
    """``value`` as a finite float (a bool is not a number); ``positive``: > 0, ``nonnegative``: >= 0,
    ``limit``: ``|value| <= limit``."""
    if isinstance(value, (bool, np.bool_)):
        raise ArmtwinError(f"{what} must be a number; got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ArmtwinError(f"{what} must be a finite number; got {shown_number(value)}") from None
    if not math.isfinite(x):
        raise ArmtwinError(f"{what} must be a finite number; got {shown_number(value)}")
    if positive and not x > 0:
        raise ArmtwinError(f"{what} must be > 0; got {value!r}")
    if nonnegative and not x >= 0:
        raise ArmtwinError(f"{what} must be >= 0; got {value!r}")
    if limit is not None and not abs(x) <= limit:
        raise ArmtwinError(f"{what} = {x:g} is implausible; expected at most {limit:g} in magnitude")
    return x


def vec3(value: Any, what: str, *, unit: str = "m", positive: bool = False, limit: float | None = None) -> np.ndarray:
    """Three finite numbers as a float array (3,): a sequence of numbers or numeric strings
    (``limit``: each at most that in magnitude).

    ``unit`` only shapes the message (``"m"``: x y z in metres; ``"joint"``: joint values base
    to tip).
    """
    meaning = "x y z in metres" if unit == "m" else "joint values, base to tip" if unit == "joint" else unit
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ArmtwinError(f"{what} must be three finite numbers ({meaning}); got {value!r}")
    items = list(value)
    if len(items) != 3:
        raise ArmtwinError(f"{what} must be three finite numbers ({meaning}); got {len(items)} values {value!r}")
    if isinstance(value, np.ndarray) and value.dtype.kind not in "iuf":
        raise ArmtwinError(f"{what} must be three finite numbers ({meaning}); got an array of {value.dtype}")
    out = np.empty(3)
    for i, v in enumerate(items):
        try:
            out[i] = finite(v, what, positive=positive)
        except ArmtwinError:
            raise ArmtwinError(f"{what} must be three finite numbers ({meaning}"
                               f"{', each > 0' if positive else ''}); got {shown_number(value)}") from None
    if limit is not None and np.any(np.abs(out) > limit):
        raise ArmtwinError(f"{what} {fmt_vec(out)} is implausible; expected each value at most {limit:g} in magnitude")
    return out


def fmt_vec(v, digits: int = 4, *, signed: bool = False) -> str:
    """``(x, y, z)`` with ``digits`` decimals; ``None`` prints as a dash."""
    if v is None:
        return "—"
    spec = f"{'+' if signed else ''}.{digits}f"
    return "(" + ", ".join(format(float(x), spec) for x in np.asarray(v, dtype=float).reshape(-1)) + ")"


def json_safe(obj: Any) -> Any:
    """``obj`` with numpy arrays and scalars as Python values and every non-finite float as
    None, so ``json.dumps(..., allow_nan=False)`` writes strict JSON (``NaN`` is not JSON)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj
