"""The HEBI X-series arm through hebi-py (lazily imported; extra ``armtwin[hebi]``).

``connect()`` finds the group with ``hebi.Lookup`` and ``get_group_from_names`` (or uses a
group handed in, e.g. ``hebi.util.create_imitation_group(3)``, which ``imitation=True`` creates
itself: the HEBI path of every command without modules), sets the command lifetime
explicitly and the feedback frequency. ``read()`` paces on ``get_next_feedback(timeout_ms)``;
M-stop and ``position_limit_state`` come from the feedback and are reported as flags.
hebi-py does not clamp commands to joint limits: the safety layer above does.
"""
from __future__ import annotations

import ctypes
import time
from typing import Any

import numpy as np

from armtwin.errors import ArmtwinError

from .backend import BaseBackend, JointMapping, JointState, check_command
from .errors import BridgeFault

#: raw values of HEBI's ``MstopState`` and ``PositionLimitState`` enums (hebi-py docs)
MSTOP_TRIGGERED = 0
POSITION_LIMIT_BELOW, POSITION_LIMIT_ABOVE = 0, 4


def import_hebi():
    """``import hebi`` or a clear ArmtwinError naming the extra to install."""
    import contextlib
    import io

    try:
        # hebi-py prints a notice about its optional keyboard helper (pynput) on stdout
        with contextlib.redirect_stdout(io.StringIO()):
            import hebi
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ArmtwinError("the hebi backend needs hebi-py; install it with: pip install 'armtwin[hebi]'") from exc
    return hebi


def _enum_present(fbk, field_name: str) -> np.ndarray | None:
    """Which modules actually reported the feedback enum ``field_name`` (bool per module), via
    hebi's own ``hwFeedbackHasField``; None if this hebi-py version does not expose it.

    Needed because an unset enum reads as raw 0 - for ``mstop_state`` that is "Triggered" - and
    the imitation group never sets it.
    """
    try:
        from hebi._internal.ffi import _marshalling as marshalling
        from hebi._internal.ffi._message_enums import FeedbackEnumField

        field = getattr(FeedbackEnumField, field_name)
        bit = marshalling._feedback_metadata.enum_field_bitfield_offset_ + field.value
        out = np.zeros(fbk.size, dtype=bool)
        marshalling.api.hwFeedbackHasField(out.ctypes.data_as(ctypes.POINTER(ctypes.c_bool)),
                                           fbk._refs, fbk.size, bit)
        return out
    except Exception:  # internals moved: fall back to trusting the raw values
        return None


def mstop_triggered(mstop_state, present=None) -> bool:
    """The M-stop decision: True when any module that reports an M-stop state reports it
    triggered (raw 0). ``present`` masks modules that did not report the field."""
    state = np.asarray(mstop_state).reshape(-1)
    mask = np.ones(state.shape, dtype=bool) if present is None else np.asarray(present, dtype=bool).reshape(-1)
    return bool(np.any((state == MSTOP_TRIGGERED) & mask))


def position_limit_violated(limit_state, present=None) -> bool:
    """True when a module reports its position below or above its safety limits."""
    state = np.asarray(limit_state).reshape(-1)
    mask = np.ones(state.shape, dtype=bool) if present is None else np.asarray(present, dtype=bool).reshape(-1)
    return bool(np.any(((state == POSITION_LIMIT_BELOW) | (state == POSITION_LIMIT_ABOVE)) & mask))


def feedback_flags(fbk) -> tuple[str, ...]:
    """Device flags of a real ``hebi.GroupFeedback``: ``mstop`` and ``position-limit``."""
    flags = []
    if mstop_triggered(fbk.mstop_state, _enum_present(fbk, "MstopState")):
        flags.append("mstop")
    if position_limit_violated(fbk.position_limit_state, _enum_present(fbk, "PositionLimitState")):
        flags.append("position-limit")
    return tuple(flags)


class HebiBackend(BaseBackend):
    """A HEBI group of three modules ``names`` in ``family`` (model joint order)."""

    def __init__(self, ps=None, *, family: str = "Arm", names=("J1_base", "J2_shoulder", "J3_elbow"),
                 group=None, imitation: bool = False, mapping: JointMapping | None = None,
                 lookup_wait_s: float = 2.0, lookup_timeout_ms: int = 1000, feedback_timeout_ms: int = 50,
                 command_lifetime_ms: int = 250, feedback_hz: float = 100.0):
        if mapping is None:
            mapping = JointMapping.from_params(ps) if ps is not None else JointMapping.identity()
        self.mapping = mapping
        self.family = family
        self.names = list(names)
        self.group: Any = group          # a hebi.Group once connected
        self.imitation = bool(imitation)    # hebi-py's offline group instead of modules on the LAN
        self.lookup_wait_s = lookup_wait_s
        self.lookup_timeout_ms = int(lookup_timeout_ms)
        self.feedback_timeout_ms = int(feedback_timeout_ms)
        self.command_lifetime_ms = int(command_lifetime_ms)
        self.feedback_hz = float(feedback_hz)
        self._fbk: Any = None
        self._cmd: Any = None
        self._n = 0
        self._last = JointState(0.0, np.zeros(3), None, 0, False)

    def connect(self) -> None:
        hebi = import_hebi()
        if self.group is None and self.imitation:
            self.group = hebi.util.create_imitation_group(3)
        if self.group is None:
            lookup = hebi.Lookup()
            time.sleep(self.lookup_wait_s)       # let the broadcast find the modules
            self.group = lookup.get_group_from_names([self.family], self.names,
                                                     timeout_ms=self.lookup_timeout_ms)
            if self.group is None:
                raise BridgeFault("no-device", f"no HEBI group with family {self.family!r} and modules "
                                               f"{self.names} answered on the network; expected the "
                                               "arm powered and on this computer's LAN (check with Scope)")
        if self.group.size != 3:
            raise BridgeFault("no-device", f"HEBI group has {self.group.size} modules; expected 3 "
                                           "(model joint order, base to tip)")
        self.group.command_lifetime = self.command_lifetime_ms
        self.group.feedback_frequency = self.feedback_hz
        self._fbk = hebi.GroupFeedback(self.group.size)
        self._cmd = hebi.GroupCommand(self.group.size)
        self.connected = True

    def read(self) -> JointState:
        if not self.connected:
            raise BridgeFault("disconnected", "HEBI backend is not connected; call connect() first")
        got = self.group.get_next_feedback(timeout_ms=self.feedback_timeout_ms, reuse_fbk=self._fbk)
        if got is None:
            last = self._last
            return JointState(last.t, last.q, last.dq, last.seq, False)
        fbk = self._fbk
        now = self.clock()
        seq = np.asarray(fbk.sequence_number)
        self._n += 1
        # the imitation group leaves sequence_number at 0: fall back to counting packets
        seq_value = int(seq.min()) if np.any(seq) else self._n
        q = self.mapping.to_model(np.asarray(fbk.position, dtype=float))
        dq_real = np.asarray(fbk.velocity, dtype=float)
        dq = self.mapping.dq_to_model(dq_real) if np.all(np.isfinite(dq_real)) else None
        state = JointState(now, q, dq, seq_value, bool(np.all(np.isfinite(q))), feedback_flags(fbk))
        self._last = state
        return state

    def write(self, q_target) -> None:
        q = check_command(q_target)
        if not self.connected:
            raise BridgeFault("disconnected", "HEBI backend is not connected; call connect() first")
        self._cmd.position = self.mapping.to_real(q)
        if not self.group.send_command(self._cmd):
            raise BridgeFault("disconnected", "hebi-py could not send the command to the group")

    def stop(self) -> None:
        """Hold the last measured position (a fresh position command at the feedback)."""
        if self.connected and self._last.valid:
            self._cmd.position = self.mapping.to_real(self._last.q)
            self.group.send_command(self._cmd)

    def close(self) -> None:
        if self.connected and self._cmd is not None:
            self._cmd.position = np.full(self.group.size, np.nan)   # NaN = not commanded
            self.group.send_command(self._cmd)
        self.connected = False
