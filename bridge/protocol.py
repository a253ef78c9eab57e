"""The armtwin serial line protocol (host side), shared by the Makeblock driver, the serial
gripper and the firmware emulator. ``bridge/firmware/PROTOCOL.md`` is the reference; the
firmware's C++ parser (``bridge/firmware/src/protocol.cpp``) implements the same rules.

A line is ``<body>*<CS>`` followed by ``\\n`` (``\\r\\n`` accepted), where

* ``body`` is ``<seq> <VERB>[ <arg>]*``, single spaces, printable ASCII only;
* ``seq`` is a decimal integer 0..65535 (0 is reserved for unsolicited firmware lines such
  as ``READY``; the host numbers its commands 1..65535 and wraps);
* ``VERB`` is upper-case letters (``A-Z``, ``_``);
* ``CS`` is the XOR of all bytes of ``body`` as two upper-case hex digits;
* at most :data:`MAX_ARGS` arguments of at most :data:`MAX_ARG_LEN` characters.

A whole line is at most :data:`MAX_LINE` bytes including the terminator.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .errors import ProtocolError

MAX_LINE = 96
MAX_ARGS = 6       # the firmware's parser keeps at most this many arguments ...
MAX_ARG_LEN = 15   # ... of at most this many characters each
SEQ_MAX = 65535
_VERB = re.compile(r"^[A-Z_]{1,12}$")
_SEQ = re.compile(r"^(0|[1-9][0-9]{0,4})$")
_HEX = re.compile(r"^[0-9A-F]{2}$")

#: error codes the firmware answers with (``<seq> ERR <CODE> [detail]``)
ERROR_CODES = ("BADSUM", "PARSE", "LONG", "UNKNOWN", "ARGS", "RANGE", "TIMEOUT", "BRAKED")


def checksum(body: bytes | str) -> int:
    """XOR of the bytes of ``body`` (0..255)."""
    data = body.encode("ascii") if isinstance(body, str) else body
    cs = 0
    for b in data:
        cs ^= b
    return cs


@dataclass(frozen=True)
class Message:
    """One parsed protocol line."""

    seq: int
    verb: str
    args: tuple[str, ...] = ()

    def floats(self, n: int | None = None) -> list[float]:
        """The arguments as finite floats (exactly ``n`` of them when given)."""
        if n is not None and len(self.args) != n:
            raise ProtocolError("ARGS", f"{self.verb} needs {n} arguments; got {len(self.args)}")
        try:
            vals = [float(a) for a in self.args]
        except ValueError as exc:
            raise ProtocolError("ARGS", f"{self.verb} arguments must be numbers; got {self.args}") from exc
        if not all(math.isfinite(v) for v in vals):
            raise ProtocolError("ARGS", f"{self.verb} arguments must be finite; got {self.args}")
        return vals


def format_number(x: float) -> str:
    """A number as the protocol writes it: fixed point, 2 decimals, no exponent."""
    if not math.isfinite(x):
        raise ProtocolError("ARGS", f"cannot send a non-finite number ({x})")
    s = f"{x:.2f}"
    return "0.00" if s == "-0.00" else s


def encode(seq: int, verb: str, *args: object) -> bytes:
    """Encode one line (with checksum and ``\\n``); floats are written with :func:`format_number`."""
    if not 0 <= int(seq) <= SEQ_MAX:
        raise ProtocolError("PARSE", f"sequence number must be 0..{SEQ_MAX}; got {seq}")
    if not _VERB.match(verb):
        raise ProtocolError("PARSE", f"verb must be 1-12 upper-case letters; got {verb!r}")
    parts = [str(int(seq)), verb]
    for a in args:
        s = format_number(a) if isinstance(a, float) else str(a)
        if not s or any(c.isspace() or c == "*" or not 32 < ord(c) < 127 for c in s):
            raise ProtocolError("ARGS", f"argument {s!r} must be printable ASCII without spaces or '*'")
        parts.append(s)
    if len(parts) - 2 > MAX_ARGS or any(len(p) > MAX_ARG_LEN for p in parts[2:]):
        raise ProtocolError("ARGS", f"at most {MAX_ARGS} arguments of {MAX_ARG_LEN} characters; got {parts[2:]}")
    body = " ".join(parts)
    line = f"{body}*{checksum(body):02X}\n".encode("ascii")
    if len(line) > MAX_LINE:
        raise ProtocolError("LONG", f"line longer than {MAX_LINE} bytes: {line!r}")
    return line


def parse(line: bytes | str) -> Message:
    """Parse one line (terminator optional). Raises :class:`ProtocolError` with code
    ``LONG``, ``PARSE`` or ``BADSUM``."""
    raw = line.encode("latin-1") if isinstance(line, str) else bytes(line)
    if len(raw) > MAX_LINE:
        raise ProtocolError("LONG", f"line longer than {MAX_LINE} bytes")
    if raw.endswith(b"\n"):
        raw = raw[:-1]
    if raw.endswith(b"\r"):
        raw = raw[:-1]
    if any(not 32 <= b < 127 for b in raw):
        raise ProtocolError("PARSE", f"non-printable byte in line {raw!r}")
    text = raw.decode("ascii")
    star = text.rfind("*")
    if star < 0:
        raise ProtocolError("PARSE", f"missing '*<checksum>' in line {text!r}")
    body, cs_text = text[:star], text[star + 1:]
    if not _HEX.match(cs_text):
        raise ProtocolError("PARSE", f"checksum must be two upper-case hex digits; got {cs_text!r}")
    if int(cs_text, 16) != checksum(body):
        raise ProtocolError("BADSUM", f"checksum {cs_text} does not match {checksum(body):02X} of {body!r}")
    parts = body.split(" ")
    if len(parts) < 2 or any(p == "" for p in parts):
        raise ProtocolError("PARSE", f"expected '<seq> <VERB> [args]' with single spaces; got {body!r}")
    if not _SEQ.match(parts[0]) or int(parts[0]) > SEQ_MAX:
        raise ProtocolError("PARSE", f"sequence number must be 0..{SEQ_MAX}; got {parts[0]!r}")
    if not _VERB.match(parts[1]):
        raise ProtocolError("PARSE", f"verb must be upper-case letters; got {parts[1]!r}")
    args = tuple(parts[2:])
    if len(args) > MAX_ARGS or any(len(a) > MAX_ARG_LEN for a in args):
        raise ProtocolError("PARSE", f"at most {MAX_ARGS} arguments of {MAX_ARG_LEN} characters; got {args}")
    return Message(int(parts[0]), parts[1], args)


def next_seq(seq: int) -> int:
    """The host's next command number: 1..65535, wrapping (0 stays reserved)."""
    return 1 if seq >= SEQ_MAX else seq + 1
