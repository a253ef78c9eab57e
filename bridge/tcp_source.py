"""TCP sources: what measures the TCP while the arm works.

- :class:`SimTracker`: the simulated arm's tracker (:meth:`SimBackend.measure_tcp_stamped`:
  noise, glitches, drift of the true lengths) at a rate of the backend's clock.
- :class:`LineTcpSource`: a line stream any tracker script can feed, ``udp://HOST:PORT`` (bound
  here; the tracker sends datagrams to it) or a serial port (``/dev/ttyUSB0``,
  ``serial:/dev/ttyACM0?baud=115200``), one JSON object per line (docs/identify.md)::

      {"t": 12.345, "x": 0.301, "y": -0.042, "z": 0.187, "sigma": 0.001, "frame": "hebi-rrr"}

  ``t`` (s) on the arm's clock (``clock_offset`` is added first: ``time.monotonic() - time.time()``
  for a tracker that stamps Unix time), ``x, y, z`` (m) the TCP in the robot's base frame;
  ``sigma`` (m, one value or three) and ``frame`` optional, other keys ignored.

A bad line is never a crash: it is counted by reason in ``stats.rejected`` (:data:`REJECTIONS`)
with the last message in ``stats.last_rejection``, and the stream goes on. Opening a source that
cannot be opened, or a serial port that goes away, is one :class:`~armtwin.errors.ArmtwinError`.
Matching the samples' time stamps to joint samples is :class:`~armtwin.bridge.matching.TcpMatcher`.
"""
from __future__ import annotations

import json
import math
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from armtwin.errors import ArmtwinError

__all__ = ["LineTcpSource", "MAX_LINE_BYTES", "REJECTIONS", "SimTracker", "TcpLineError", "TcpSample",
           "TcpSource", "TcpSourceStats", "open_tcp_source", "parse_tcp_line"]

#: bytes: a longer line is rejected as "oversize" (and on a serial port skipped to its end)
MAX_LINE_BYTES = 1024
#: m: a TCP coordinate beyond this is a unit mix-up or garbage ("implausible")
MAX_TCP_M = 10.0
#: m: the largest standard error a line may carry
MAX_SIGMA_M = 1.0
#: why a line was rejected, by reason
REJECTIONS = {
    "garbage": "not a JSON object with numbers t, x, y, z (or not UTF-8)",
    "nonfinite": "NaN or infinite time or coordinate",
    "implausible": f"a coordinate beyond {MAX_TCP_M:g} m",
    "sigma": f"sigma not one or three numbers in (0, {MAX_SIGMA_M:g}] m",
    "frame": "a frame other than the robot's",
    "stale": "a time stamp older than the allowed age, or not after the previous line's",
    "future": "a time stamp ahead of the clock",
    "oversize": f"a line longer than {MAX_LINE_BYTES} bytes",
}
_EXPECTED = 'expected one JSON object per line: {"t": s, "x": m, "y": m, "z": m} (optional "sigma", "frame")'


@dataclass(frozen=True)
class TcpSample:
    """One TCP measurement: time ``t`` (s, the arm's clock), ``xyz`` (3,) m in the base frame,
    ``sigma`` (3,) m per axis or None (the consumer's default), ``frame`` as the line named it."""

    t: float
    xyz: np.ndarray
    sigma: np.ndarray | None = None
    frame: str | None = None


class TcpLineError(ArmtwinError):
    """A TCP line that cannot be used; ``reason`` is a key of :data:`REJECTIONS`."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def _number(obj: dict, key: str) -> float:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TcpLineError("garbage", f"{key!r} is {'missing' if v is None else repr(v)[:40]}, not a number")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise TcpLineError("nonfinite", f"{key!r} is {v!r}, not a finite number")
    return x


def _reject_constant(name: str) -> float:
    raise TcpLineError("nonfinite", f"{name} is not a finite number")


def parse_tcp_line(raw: bytes | str, *, frames: Sequence[str] | None = None,
                   max_bytes: int = MAX_LINE_BYTES) -> TcpSample:
    """One line as a :class:`TcpSample`; raises :class:`TcpLineError` naming the reason.
    ``frames``: the frame names this robot's data may carry (a line without ``frame`` passes)."""
    data = raw.encode("utf-8", "replace") if isinstance(raw, str) else bytes(raw)
    if len(data) > max_bytes:
        raise TcpLineError("oversize", f"{len(data)} bytes, more than {max_bytes}")
    try:
        text = data.decode("utf-8").strip().lstrip("\ufeff")
        obj = json.loads(text, parse_constant=_reject_constant)
    except TcpLineError:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise TcpLineError("garbage", f"not JSON: {data[:40]!r}") from None
    if not isinstance(obj, dict):
        raise TcpLineError("garbage", f"a JSON {type(obj).__name__}, not an object")
    t = _number(obj, "t")
    xyz = np.array([_number(obj, k) for k in ("x", "y", "z")])
    if np.any(np.abs(xyz) > MAX_TCP_M):
        raise TcpLineError("implausible", f"TCP {xyz.tolist()} m has a coordinate beyond {MAX_TCP_M:g} m")
    sigma = None
    if "sigma" in obj:
        s = obj["sigma"]
        vals = s if isinstance(s, list) else [s]
        if len(vals) not in (1, 3) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in vals):
            raise TcpLineError("sigma", f"sigma {str(s)[:40]} is not one or three numbers")
        sigma = np.broadcast_to(np.array(vals, dtype=float), (3,)).copy()
        if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0) or np.any(sigma > MAX_SIGMA_M):
            raise TcpLineError("sigma", f"sigma {sigma.tolist()} is not in (0, {MAX_SIGMA_M:g}] m")
    frame = obj.get("frame")
    if frame is not None:
        if not isinstance(frame, str) or len(frame) > 200:
            raise TcpLineError("garbage", "frame is not a name")
        if frames is not None and frame not in frames:
            raise TcpLineError("frame", f"frame {frame!r} is not this robot's ({', '.join(map(repr, frames))})")
    return TcpSample(t, xyz, sigma, frame)


@dataclass
class TcpSourceStats:
    """Counts of a TCP source: ``lines`` seen (blank ones not counted), ``accepted``, ``rejected``
    by reason (:data:`REJECTIONS`), the last rejection's message."""

    lines: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    last_rejection: str | None = None

    @property
    def n_rejected(self) -> int:
        return sum(self.rejected.values())


class TcpSource(Protocol):
    """What a consumer (the mirror loop) needs of a TCP source."""

    stats: TcpSourceStats

    def poll(self, timeout_s: float = 0.0) -> list[TcpSample]: ...
    def close(self) -> None: ...


def _serial_spec(spec: str) -> tuple[str, int]:
    path, baud = spec, 115200
    if path.startswith("serial:"):
        path = path[len("serial:"):]
        if path.startswith("//"):
            path = path[2:]
    if "?baud=" in path:
        path, _, b = path.partition("?baud=")
        try:
            baud = int(b)
        except ValueError:
            baud = -1
        if baud <= 0:
            raise ArmtwinError(f"TCP source {spec!r}: baud {b!r} is not a positive whole number")
    if not path:
        raise ArmtwinError(f"TCP source {spec!r} names no serial port; expected udp://HOST:PORT or a serial port")
    return path, baud


def _udp_spec(spec: str) -> tuple[str, int]:
    rest = spec[len("udp://"):]
    host, sep, port = rest.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not sep or not host or not (0 <= p <= 65535):
        raise ArmtwinError(f"TCP source {spec!r}: expected udp://HOST:PORT with PORT 0..65535 (0: any free port)")
    return host.strip("[]"), p


class LineTcpSource:
    """TCP samples from JSON lines on ``udp://HOST:PORT`` or a serial port (module docstring).

    ``frames``: the frame names accepted in a line's ``frame`` field (None: any); ``clock``: the
    arm's clock (``backend.clock``) the stamps are checked against; a stamp older than
    ``max_age_s`` or not after the previous accepted one is "stale", one more than
    ``max_future_s`` ahead "future". ``default_sigma`` (m): the standard error of lines that
    carry none (None: their samples have ``sigma=None``).
    """

    def __init__(self, spec: str, *, frames: Sequence[str] | None = None, clock: Callable[[], float] = time.monotonic,
                 clock_offset: float = 0.0, max_age_s: float = 1.0, max_future_s: float = 0.5,
                 max_line_bytes: int = MAX_LINE_BYTES, default_sigma: float | None = None):
        if default_sigma is not None and not (math.isfinite(default_sigma) and 0 < default_sigma <= MAX_SIGMA_M):
            raise ArmtwinError(f"the default TCP standard error must be in (0, {MAX_SIGMA_M:g}] m; got {default_sigma}")
        self.default_sigma = None if default_sigma is None else np.full(3, float(default_sigma))
        self.spec = str(spec)
        self.frames = None if frames is None else tuple(frames)
        self.clock = clock
        self.clock_offset = float(clock_offset)
        self.max_age_s = float(max_age_s)
        self.max_future_s = float(max_future_s)
        self.max_line_bytes = int(max_line_bytes)
        self.stats = TcpSourceStats()
        self._last_t: float | None = None
        self._buf = b""
        self._skipping = False
        self._sock: socket.socket | None = None
        self._ser: Any = None
        if self.spec.startswith("udp://"):
            host, port = _udp_spec(self.spec)
            try:
                info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
                sock = socket.socket(info[0], socket.SOCK_DGRAM)
                sock.bind(info[4])
            except OSError as exc:
                raise ArmtwinError(f"cannot listen for TCP lines on {self.spec}: {exc.strerror or exc}; "
                                   "expected a local address and a free port") from None
            sock.setblocking(False)
            self._sock = sock
        elif "://" in self.spec and not self.spec.startswith("serial:"):
            raise ArmtwinError(f"TCP source {self.spec!r}: unknown scheme; expected udp://HOST:PORT or a serial port")
        else:
            import serial  # pyserial, a core dependency of the bridge

            path, baud = _serial_spec(self.spec)
            try:
                self._ser = serial.Serial(path, baud, timeout=0)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise ArmtwinError(f"cannot open the TCP source serial port {path}: {exc}; expected a tracker "
                                   "on that port") from None

    @property
    def address(self) -> tuple[str, int] | None:
        """The bound (host, port) of a UDP source (the port chosen when 0 was asked)."""
        if self._sock is None:
            return None
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    # --- reading -------------------------------------------------------------------------------
    def _fileno(self) -> int | None:
        if self._sock is not None:
            return self._sock.fileno()
        if self._ser is not None:
            return self._ser.fileno()
        return None

    def _read_chunks(self) -> list[bytes]:
        """Everything available now: UDP datagrams, or serial bytes cut into complete lines."""
        if self._sock is not None:
            out = []
            while True:
                try:
                    data = self._sock.recv(65536)
                except (BlockingIOError, InterruptedError):
                    return out
                except OSError as exc:
                    raise ArmtwinError(f"TCP source {self.spec} failed: {exc.strerror or exc}") from None
                out.extend(data.split(b"\n"))
        if self._ser is None:
            raise ArmtwinError(f"TCP source {self.spec} is closed")
        import serial

        try:
            data = self._ser.read(max(int(self._ser.in_waiting), 1))
        except (serial.SerialException, OSError) as exc:
            raise ArmtwinError(f"TCP source {self.spec} went away: {exc}; expected the tracker to stay "
                               "connected") from None
        return self._lines_of(bytes(data))

    def _lines_of(self, data: bytes) -> list[bytes]:
        lines = []
        self._buf += data
        while True:
            head, sep, rest = self._buf.partition(b"\n")
            if not sep:
                break
            self._buf = rest
            if self._skipping:
                self._skipping = False           # the end of an oversize line
                continue
            lines.append(head)
        if len(self._buf) > self.max_line_bytes and not self._skipping:
            lines.append(self._buf)              # counted as oversize; its tail is skipped
            self._skipping = True
        if self._skipping:
            self._buf = b""
        return lines

    def _accept(self, raw: bytes) -> TcpSample | None:
        if not raw.strip():
            return None
        self.stats.lines += 1
        try:
            s = parse_tcp_line(raw, frames=self.frames, max_bytes=self.max_line_bytes)
            t = s.t + self.clock_offset
            now = float(self.clock())
            if now - t > self.max_age_s:
                raise TcpLineError("stale", f"time stamp {t:.3f} s is {now - t:.3f} s old (more than {self.max_age_s:g} s)")
            if t - now > self.max_future_s:
                raise TcpLineError("future", f"time stamp {t:.3f} s is {t - now:.3f} s ahead of the clock")
            if self._last_t is not None and t <= self._last_t:
                raise TcpLineError("stale", f"time stamp {t:.3f} s is not after the previous line's {self._last_t:.3f} s")
        except TcpLineError as exc:
            self.stats.rejected[exc.reason] = self.stats.rejected.get(exc.reason, 0) + 1
            self.stats.last_rejection = f"TCP line {self.stats.lines} from {self.spec}: {exc}; {_EXPECTED}"
            return None
        self._last_t = t
        self.stats.accepted += 1
        sigma = s.sigma if s.sigma is not None or self.default_sigma is None else self.default_sigma.copy()
        return TcpSample(t, s.xyz, sigma, s.frame)

    def poll(self, timeout_s: float = 0.0) -> list[TcpSample]:
        """The samples that arrived (waiting up to ``timeout_s`` for the first), in order."""
        deadline = time.monotonic() + max(float(timeout_s), 0.0)
        out: list[TcpSample] = []
        while True:
            for raw in self._read_chunks():
                s = self._accept(raw)
                if s is not None:
                    out.append(s)
            left = deadline - time.monotonic()
            if out or left <= 0:
                return out
            fd = self._fileno()
            if fd is None:
                return out
            select.select([fd], [], [], left)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._ser is not None:
            self._ser.close()
            self._ser = None

    def __enter__(self) -> "LineTcpSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SimTracker:
    """The simulated arm's tracker: one :meth:`SimBackend.measure_tcp_stamped` every
    ``1/rate_hz`` s of the backend's clock (stamped with the tick of the state it measured),
    with ``sigma`` (default the backend's ``tcp_noise``, None when that is 0)."""

    def __init__(self, backend: Any, *, rate_hz: float = 20.0, sigma: float | None = None):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ArmtwinError(f"the tracker rate must be > 0 Hz; got {rate_hz}")
        self.backend = backend
        self.period = 1.0 / float(rate_hz)
        s = float(backend.tcp_noise) if sigma is None else float(sigma)
        self.sigma = np.full(3, s) if s > 0 else None
        self.stats = TcpSourceStats()
        self._last: float | None = None

    def poll(self, timeout_s: float = 0.0) -> list[TcpSample]:
        now = float(self.backend.clock())
        if self._last is not None and now - self._last < self.period - 1e-9:
            return []
        self._last = now
        t, xyz = self.backend.measure_tcp_stamped()
        self.stats.lines += 1
        self.stats.accepted += 1
        return [TcpSample(float(t), xyz, None if self.sigma is None else self.sigma.copy(), None)]

    def close(self) -> None:
        pass


def open_tcp_source(spec: str, *, backend: Any = None, **options: Any) -> TcpSource:
    """``"sim"`` (the sim backend's tracker; options of :class:`SimTracker`), ``udp://HOST:PORT``
    or a serial port (options of :class:`LineTcpSource`)."""
    if spec == "sim":
        if backend is None or not hasattr(backend, "measure_tcp_stamped"):
            raise ArmtwinError("the sim TCP source needs the sim backend; use udp://HOST:PORT or a serial port "
                               "with real arms")
        return SimTracker(backend, **options)
    return LineTcpSource(spec, **options)
