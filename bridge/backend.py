"""The backend protocol every arm (simulated, HEBI, Makeblock) implements, the joint state it
returns and the per-joint real <-> model mapping. Drivers are created by name through
:func:`armtwin.bridge.registry.open_backend`.

All backends speak the *model*: joint vectors in model joint order (base to tip), SI units
(rad, m for a prismatic joint). A hardware backend converts with :class:`JointMapping`:
``q_model = scale * q_real + offset`` (``ps.mapping_scale``, ``ps.mapping_offset``; the
original HEBI arm needed J2 and J3 scale -1 and a J3 offset of 0.5 rad).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from armtwin.errors import ArmtwinError

from .errors import BridgeFault


@dataclass(frozen=True)
class JointState:
    """One feedback sample.

    ``t`` is when the joints were measured, on the backend's clock (``backend.clock()``), so
    ``backend.clock() - t`` is the feedback age; ``q`` model joints (SI); ``dq`` joint
    velocities or ``None`` where the device does not report them; ``seq`` the feedback
    sequence number; ``valid`` False when no fresh feedback arrived (then ``q`` repeats the last
    known value); ``flags`` device conditions such as ``"mstop"`` or ``"position-limit"``.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray | None
    seq: int
    valid: bool
    flags: tuple[str, ...] = field(default=())

    def age(self, now: float) -> float:
        """Seconds since the joints were measured, on the backend clock that gave ``now``."""
        return float(now) - float(self.t)

    def stale(self, now: float, limit_s: float) -> bool:
        """True when the sample is older than ``limit_s`` seconds (or carries no fresh
        feedback at all): the one staleness rule of the safety layer and the mirror log."""
        return (not self.valid) or self.age(now) > limit_s


@runtime_checkable
class Backend(Protocol):
    """What the safety layer, the mirror loop and the measurement workflow need from an arm."""

    def connect(self) -> None: ...
    def read(self) -> JointState: ...
    def write(self, q_target) -> None: ...
    def stop(self) -> None: ...
    def close(self) -> None: ...
    def clock(self) -> float: ...
    def sleep(self, dt: float) -> None: ...


class BaseBackend:
    """Shared behaviour: a monotonic clock, sleeping, and the context manager
    (``with backend:`` connects, and stops then closes on the way out)."""

    n_joints = 3
    connected = False

    def connect(self) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError
    #: the finest joint step the device commands and reports, per model joint (rad, or m for a
    #: prismatic joint); None: finer than any tolerance asked of it. The safety layer never waits
    #: for a joint to settle closer to its target than this allows.
    @property
    def resolution(self) -> "np.ndarray | None":
        return None

    @property
    def joint_speed(self) -> "np.ndarray | None":
        """How fast the device moves each model joint at most (rad/s, or m/s for a prismatic
        joint); None: at least as fast as the safety layer's ramp (the velocity limits). The
        safety layer budgets a motion's time from the slower of the two, per joint."""
        return None

    def clock(self) -> float:
        return time.monotonic()

    def sleep(self, dt: float) -> None:
        if dt > 0:
            time.sleep(dt)

    def __enter__(self):
        if not self.connected:
            self.connect()
        return self

    def __exit__(self, *exc):
        try:
            if self.connected:
                self.stop()
        finally:
            self.close()


class JointMapping:
    """Per-joint affine map between the device's joints (``real``) and the model's."""

    def __init__(self, scale, offset):
        self.scale = np.asarray(scale, dtype=float).reshape(-1)
        self.offset = np.asarray(offset, dtype=float).reshape(-1)
        if self.scale.shape != self.offset.shape:
            raise ArmtwinError(f"mapping scale and offset must have the same length; got "
                               f"{self.scale.size} and {self.offset.size}")
        if not (np.all(np.isfinite(self.scale)) and np.all(np.isfinite(self.offset))):
            raise ArmtwinError("mapping scale and offset must be finite numbers")
        if np.any(self.scale == 0):
            raise ArmtwinError(f"mapping scale must be non-zero for every joint; got {self.scale.tolist()}")

    @classmethod
    def from_params(cls, ps) -> "JointMapping":
        """The mapping of a parameter set (``ps.mapping_scale``, ``ps.mapping_offset``)."""
        return cls(ps.mapping_scale, ps.mapping_offset)

    @classmethod
    def identity(cls, n: int = 3) -> "JointMapping":
        return cls(np.ones(n), np.zeros(n))

    def to_model(self, q_real) -> np.ndarray:
        return self.scale * np.asarray(q_real, dtype=float) + self.offset

    def to_real(self, q_model) -> np.ndarray:
        return (np.asarray(q_model, dtype=float) - self.offset) / self.scale

    def dq_to_model(self, dq_real) -> np.ndarray:
        return self.scale * np.asarray(dq_real, dtype=float)


def check_command(q, n: int = 3) -> np.ndarray:
    """A joint command as a float vector of length ``n``; raises ``BridgeFault('command')``
    when it has the wrong length or non-finite values."""
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BridgeFault("command", f"joint command must be {n} numbers; got {q!r}") from exc
    if arr.shape != (n,):
        raise BridgeFault("command", f"joint command must have {n} values (model joint order); "
                                     f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise BridgeFault("command", f"joint command must be finite; got {arr.tolist()}")
    return arr
