"""A Python emulator of the armtwin Makeblock firmware (``bridge/firmware/src/main.cpp``).

It speaks the line protocol of :mod:`armtwin.bridge.protocol` on the leader side of a
pseudo-terminal pair (``os.openpty``, follower in raw mode), so the host driver opens
``emulator.port`` with a real ``serial.Serial`` and pyserial's own code runs unchanged.
Like a MegaPi with auto-reset (DTR), the emulated board restarts when the host opens the port:
on Linux the leader runs in packet mode (``TIOCPKT``) and pyserial's input flush on open
arrives as a ``TIOCPKT_FLUSHREAD`` event, after which READY follows ``boot_delay_s`` later. Where
packet mode is unavailable the board boots once, at :meth:`start`.

The emulated servos move towards their targets at the commanded speed (MS-12A:
``moveTo(id, angle_deg, speed_rpm)``), report whole degrees like ``getAngleRequest``, and
the watchdog brakes them when no valid command arrives in time. Fault knobs (attributes you
may set while it runs): ``garble_replies`` (corrupt the checksum of the next N replies),
``noise_lines`` (send N lines of line noise before the next reply), ``servo_timeout``
(servo id that stops answering: READ and MOVE answer ``ERR TIMEOUT``), ``silent`` (answer
nothing), ``lie_age`` (READ replies report this age, in ms, instead of the time the read took:
a negative one claims angles from the future, a huge one angles from long before the request;
any text, such as ``nan``, is sent as it is) for the next ``lie_replies`` READs (None: all of
them), after which ``after_lies`` (``"silent"`` or ``"garble"``) starts at once, and the methods
:meth:`reboot` (prints READY again, as after a brown-out) and :meth:`unplug` (closes the pty: the
host sees the device disappear). ``lies_sent`` records, for each lying reply, how many commands
had been received by then, so a test counts what the host sent after it.
"""
from __future__ import annotations

import fcntl
import os
import select
import struct
import termios
import threading
import time
import tty

from .errors import ProtocolError
from .protocol import encode, format_number, parse

FIRMWARE_NAME = "armtwin-mb"
FIRMWARE_VERSION = "1"
_TIOCPKT = getattr(termios, "TIOCPKT", None)
_TIOCPKT_FLUSHREAD = 0x01                 # <linux/tty.h>: the follower's input queue was flushed


class FirmwareEmulator:
    """Emulated firmware for ``n_servos`` MS-12A servos (and optionally the serial gripper).

    ``angle_limits_deg`` are the firmware's own guard rails (MOVE outside answers
    ``ERR RANGE``); ``watchdog_ms`` 0 disables the watchdog.
    """

    def __init__(self, n_servos: int = 3, *, boot_delay_s: float = 0.0, watchdog_ms: int = 500,
                 angle_limits_deg: float = 3600.0, gripper: bool = False):
        self.n = n_servos
        self.boot_delay_s = boot_delay_s
        self.default_watchdog_ms = watchdog_ms
        self.angle_limits_deg = angle_limits_deg
        self.gripper = gripper
        self.lock = threading.Lock()
        self.angles = [0.0] * n_servos        # true servo angles (deg)
        self.targets = [0.0] * n_servos
        self.speed_dps = [0.0] * n_servos
        self.garble_replies = 0
        self.noise_lines = 0
        self.servo_timeout: int | None = None
        self.silent = False
        self.lie_age: str | float | None = None
        self.lie_replies: int | None = None
        self.after_lies: str | None = None
        self.lies_sent: list[int] = []        # len(received) at each lying READ reply
        self._silence_after_reply = False
        self.received: list = []              # parsed host commands, in order
        self.bad_lines = 0                    # host lines the firmware rejected
        self.watchdog_trips = 0
        self.boots = 0
        self._leader, self._follower = os.openpty()
        tty.setraw(self._follower)
        self.port = os.ttyname(self._follower)
        self._packet = _enable_packet_mode(self._leader)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._boot_state()

    # --- life cycle -------------------------------------------------------------------------
    def _boot_state(self) -> None:
        self.braked = False
        self.grip_state = "OPEN"
        self.watchdog_ms = self.default_watchdog_ms
        self.last_valid = None            # watchdog armed by the first valid command
        self.last_read_t = time.monotonic()
        self.boot_t = time.monotonic()
        self.ready_sent = False
        self.boots += 1

    def start(self) -> "FirmwareEmulator":
        self._thread = threading.Thread(target=self._run, name="fw-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_fds()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _close_fds(self) -> None:
        for name in ("_leader", "_follower"):
            fd = getattr(self, name)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)

    def unplug(self) -> None:
        """Pull the cable: stop answering and close both ends of the pty."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._close_fds()

    def reboot(self) -> None:
        """Reset the firmware (servos keep their physical angle); READY is printed again."""
        with self.lock:
            self._boot_state()

    # --- servo model ---------------------------------------------------------------------------
    def _advance(self, dt: float) -> None:
        for i in range(self.n):
            if self.braked:
                continue
            err = self.targets[i] - self.angles[i]
            step = self.speed_dps[i] * dt
            self.angles[i] = self.targets[i] if abs(err) <= step else self.angles[i] + step * (1 if err > 0 else -1)

    # --- I/O -----------------------------------------------------------------------------------
    def _send(self, line: bytes) -> None:
        if self.silent or self._leader is None:
            return
        for _ in range(self.noise_lines):
            os.write(self._leader, b"\x13#~ noise ~#\r\n")
        self.noise_lines = 0
        if self.garble_replies > 0:
            self.garble_replies -= 1
            star = line.rfind(b"*")
            bad = (int(line[star + 1:star + 3], 16) ^ 0x5A)
            line = line[:star + 1] + f"{bad:02X}".encode() + b"\n"
        os.write(self._leader, line.replace(b"\n", b"\r\n"))  # Serial.println ends with \r\n

    def _run(self) -> None:
        buf = b""
        last = time.monotonic()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._leader], [], [], 0.005)
            except (OSError, ValueError, TypeError):
                return
            now = time.monotonic()
            with self.lock:
                self._advance(now - last)
                last = now
                if not self.ready_sent and now - self.boot_t >= self.boot_delay_s:
                    self.ready_sent = True
                    self._send(encode(0, "READY", FIRMWARE_NAME, FIRMWARE_VERSION))
                if (self.watchdog_ms and self.last_valid is not None and not self.braked
                        and (now - self.last_valid) * 1000.0 > self.watchdog_ms):
                    self.braked = True
                    self.watchdog_trips += 1
                    self._send(encode(0, "EVT", "WATCHDOG"))
            if not ready:
                continue
            try:
                chunk = os.read(self._leader, 4096)
            except OSError:
                return
            if not chunk:
                return
            if self._packet:
                if chunk[0] != 0:             # a control event, no data
                    if chunk[0] & _TIOCPKT_FLUSHREAD:
                        with self.lock:       # the host opened the port: DTR resets the board
                            self._boot_state()
                        buf = b""
                    continue
                chunk = chunk[1:]
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                with self.lock:
                    if self.ready_sent:       # the boot loader eats what comes before READY
                        self._handle(line)
            if len(buf) > 256:
                buf = b""

    def _handle(self, raw: bytes) -> None:
        try:
            msg = parse(raw)
        except ProtocolError as exc:
            self.bad_lines += 1
            self._send(encode(0, "ERR", exc.code))
            return
        self.received.append(msg)
        seq = msg.seq
        try:
            reply = self._dispatch(msg)
        except ProtocolError as exc:
            self._send(encode(seq, "ERR", exc.code))
            return
        self.last_valid = time.monotonic()
        self._send(encode(seq, *reply))
        if self._silence_after_reply:
            self._silence_after_reply = False
            self.silent = True

    def _lie(self) -> str:
        """The lying age of this READ reply (and, when the last lie is told, ``after_lies``)."""
        lie = self.lie_age
        text = format_number(float(lie)) if isinstance(lie, (int, float)) else str(lie)
        self.lies_sent.append(len(self.received))
        if self.lie_replies is not None:
            self.lie_replies -= 1
            if self.lie_replies <= 0:
                self.lie_age = None
                if self.after_lies == "silent":
                    self._silence_after_reply = True
                elif self.after_lies == "garble":
                    self.garble_replies = 10 ** 9
        return text

    def _dispatch(self, msg) -> tuple:
        v = msg.verb
        if v == "HELLO":
            return ("HELLO", FIRMWARE_NAME, FIRMWARE_VERSION, self.n)
        if v == "MOVE":
            if len(msg.args) not in (self.n, self.n + 1):
                raise ProtocolError("ARGS", "MOVE needs one angle per servo and an optional speed")
            vals = msg.floats()
            angles, rpm = vals[: self.n], (vals[self.n] if len(vals) > self.n else 10.0)
            if any(abs(a) > self.angle_limits_deg for a in angles) or not 0 < rpm <= 50:
                raise ProtocolError("RANGE", "angle or speed out of range")
            if self.servo_timeout is not None:
                raise ProtocolError("TIMEOUT", f"servo {self.servo_timeout}")
            self.braked = False
            for i, a in enumerate(angles):
                self.targets[i] = float(round(a))       # moveTo takes whole degrees
                self.speed_dps[i] = rpm * 6.0
            return ("OK",)
        if v == "READ":
            if msg.args:
                raise ProtocolError("ARGS", "READ takes no arguments")
            if self.servo_timeout is not None:
                raise ProtocolError("TIMEOUT", f"servo {self.servo_timeout}")
            now = time.monotonic()
            age_ms = int((now - self.last_read_t) * 1000.0) % 5   # reading takes a few ms
            self.last_read_t = now
            angles = [format_number(float(round(a))) for a in self.angles]
            if self.lie_age is not None and (self.lie_replies is None or self.lie_replies > 0):
                return ("ANG", *angles, self._lie())
            return ("ANG", *angles, age_ms)
        if v == "ZERO":
            self.angles = [0.0] * self.n
            self.targets = [0.0] * self.n
            return ("OK",)
        if v == "BRAKE":
            self.braked = True
            self.targets = list(self.angles)
            return ("OK",)
        if v == "WDOG":
            (ms,) = msg.floats(1)
            if not 0 <= ms <= 60000:
                raise ProtocolError("RANGE", "watchdog must be 0..60000 ms")
            self.watchdog_ms = int(ms)
            return ("OK",)
        if v == "GRIP" and self.gripper:
            if msg.args == ("OPEN",):
                self.grip_state = "OPEN"
            elif msg.args == ("CLOSE",):
                self.grip_state = "CLOSED"
            elif msg.args != ("STATE",):
                raise ProtocolError("ARGS", "GRIP takes OPEN, CLOSE or STATE")
            return ("GRIP", self.grip_state)
        raise ProtocolError("UNKNOWN", v)


def _enable_packet_mode(fd: int) -> bool:
    """Put a pty leader into packet mode (Linux); False where the platform has none."""
    if _TIOCPKT is None:
        return False
    try:
        fcntl.ioctl(fd, _TIOCPKT, struct.pack("i", 1))
    except OSError:
        return False
    return True
