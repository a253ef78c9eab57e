"""Fault types of the hardware bridge.

Every fault the safety layer or a backend detects is a :class:`BridgeFault`, a subclass of
:class:`armtwin.urdf.ArmtwinError`, so the command line prints it as a one-line message.
``fault.kind`` names the fault class for programs (and tests) that react to it.
"""
from __future__ import annotations

from armtwin.errors import ArmtwinError

#: fault kinds raised by the bridge, with what each one means
FAULT_KINDS = {
    "no-device": "the device could not be opened or found at connect()",
    "disconnected": "the device went away during a session and did not come back in time",
    "timeout": "feedback missing for too many consecutive cycles",
    "stale": "feedback older than the allowed age",
    "clock": "a sample's measurement time or device age is impossible: in the future, not finite, going back, "
             "or older than the request it answers",
    "feedback": "a sample marked valid carries non-finite joint values",
    "frozen": "feedback sequence number stopped advancing",
    "rehome": "the device rebooted mid-session (unexpected READY); re-home before moving",
    "command": "a command was rejected (wrong length, non-finite)",
    "collision": "the twin predicts a collision for the commanded pose",
    "tracking": "measured joints deviate from the command beyond the tolerance",
    "mstop": "the emergency stop (M-stop) is pressed",
    "limit": "the device reports a joint beyond its position limits",
    "settle": "the arm did not settle at the target in time",
    "protocol": "a line from the device could not be parsed or failed its checksum",
    "device": "the device answered a command with an error line",
}


class BridgeFault(ArmtwinError):
    """A fault detected by the bridge; ``kind`` is one of :data:`FAULT_KINDS`."""

    def __init__(self, kind: str, message: str):
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {kind!r}")
        super().__init__(f"{kind}: {message}")
        self.kind = kind


class ProtocolError(BridgeFault):
    """A malformed line on the serial protocol; ``code`` is the protocol's error code."""

    def __init__(self, code: str, message: str):
        super().__init__("protocol", f"{code}: {message}")
        self.code = code
