"""Host driver for the armtwin firmware on a Makeblock board (MS-12A smart servos) over
pyserial, speaking :mod:`armtwin.bridge.protocol`.

:class:`SerialLink` is the request/response layer (sequence numbers, checksums, the boot
``READY`` line, unsolicited events, bounded reconnect); :class:`MakeblockBackend` maps it onto
the backend protocol. The servos report whole degrees; the device's joints are the servo
angles in radians, mapped to model joints with ``ps.mapping_scale`` / ``ps.mapping_offset``.
"""
from __future__ import annotations

from typing import Any

import time

import numpy as np
from numpy.typing import ArrayLike

from .backend import BaseBackend, JointMapping, JointState, check_command
from .errors import BridgeFault, ProtocolError
from .protocol import Message, encode, next_seq, parse


#: rpm: the fastest MOVE the firmware accepts (MeSmartServo moveTo's speed range)
MAX_SERVO_RPM = 50.0
#: the board drives three servos: the Makeblock arm (makeblock-rrp) and nothing else
MAKEBLOCK_JOINTS = 3
#: s: how much older than its request a READ reply's angles may claim to be (the firmware reads
#: the servos after the request arrives and counts whole milliseconds)
AGE_SLACK_S = 0.005


def _serial():
    import serial  # pyserial is a core dependency of the bridge

    return serial


class SerialLink:
    """One serial connection to armtwin firmware.

    ``port_finder`` (optional) is called before each reconnect attempt and returns the port
    name to try (a board can come back under another name); by default the same port.
    """

    def __init__(self, port: str, *, baud: int = 115200, timeout_s: float = 0.1,
                 ready_timeout_s: float = 3.0, reconnect_attempts: int = 3,
                 reconnect_delay_s: float = 0.3, port_finder: Any = None, expect_name: str | None = None):
        self.port = port
        self.baud = baud
        self.timeout_s = timeout_s
        self.ready_timeout_s = ready_timeout_s
        self.reconnect_attempts = reconnect_attempts
        self.reconnect_delay_s = reconnect_delay_s
        self.port_finder = port_finder
        self.expect_name = expect_name
        self.ser = None
        self.seq = 0
        self.rebooted = False        # an unexpected READY arrived: re-home required
        self.events: list[str] = []  # unsolicited EVT lines (e.g. WATCHDOG)
        self.bad_lines = 0           # lines that failed parsing or their checksum
        self.device_errors = 0       # seq-0 ERR lines (the firmware could not parse our line)
        self.firmware: tuple[str, ...] = ()
        self._reconnecting = False

    # --- opening ---------------------------------------------------------------------------
    def open(self) -> None:
        serial = _serial()
        try:
            self.ser = serial.Serial(self.port, self.baud, timeout=self.timeout_s,
                                     write_timeout=1.0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.ser = None
            raise BridgeFault("no-device", f"cannot open serial port {self.port}: {exc}; expected a "
                                           "board running the armtwin firmware on that port") from exc
        self._await_ready()

    def _await_ready(self) -> None:
        """Opening resets an AVR board (DTR): wait for READY, else ask HELLO."""
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            msg = self._read_msg()
            if msg is not None and msg.seq == 0 and msg.verb == "READY":
                self.firmware = msg.args
                break
        reply = self.request("HELLO", _boot=True)
        if reply is None or reply.verb != "HELLO" or (self.expect_name and reply.args[:1] != (self.expect_name,)):
            port = self.port
            self.close()
            raise BridgeFault("no-device", f"no armtwin firmware answered on {port} within "
                                           f"{self.ready_timeout_s:.1f}s (got {reply}); expected a READY "
                                           "line and a HELLO reply (flash bridge/firmware)")
        self.firmware = reply.args
        self.rebooted = False

    def close(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except Exception:
                pass
            self.ser = None

    # --- lines -----------------------------------------------------------------------------
    def _read_msg(self, deadline: float | None = None) -> Message | None:
        """One parsed line, or None on timeout / a bad line (counted). Raises SerialException.
        With ``deadline`` (``time.monotonic()``), the wait for the line ends by then."""
        ser = self.ser
        if ser is None:
            raise _serial().SerialException("the serial link is closed")
        cut = deadline is not None and deadline - time.monotonic() < self.timeout_s
        if cut and deadline is not None:
            ser.timeout = max(deadline - time.monotonic(), 0.0)
        try:
            raw = ser.readline()
        finally:
            if cut:
                ser.timeout = self.timeout_s
        if not raw:
            return None
        if not raw.endswith(b"\n"):      # partial line at the timeout
            self.bad_lines += 1
            return None
        try:
            return parse(raw)
        except ProtocolError:
            self.bad_lines += 1
            return None

    def _handle_unsolicited(self, msg: Message, boot: bool) -> None:
        if msg.verb == "READY":
            if not boot:
                self.rebooted = True
        elif msg.verb == "EVT":
            self.events.append(" ".join(msg.args))
        elif msg.verb == "ERR":
            self.device_errors += 1

    def request(self, verb: str, *args, timeout_s: float | None = None, _boot: bool = False) -> Message | None:
        """Send one command and wait for the reply with the same sequence number.
        Returns None on timeout; reconnects (bounded) when the device goes away."""
        if self.ser is None:
            raise BridgeFault("disconnected", f"serial port {self.port} is not open")
        serial = _serial()
        self.seq = next_seq(self.seq)
        line = encode(self.seq, verb, *args)
        deadline = time.monotonic() + (self.timeout_s * 3 if timeout_s is None else timeout_s)
        try:
            self.ser.write(line)
            while time.monotonic() < deadline:
                msg = self._read_msg(deadline)
                if msg is None:
                    continue
                if msg.seq == 0:
                    self._handle_unsolicited(msg, _boot)
                    continue
                if msg.seq == self.seq:
                    return msg
                # a late reply to an earlier command: drop it
            return None
        except (serial.SerialException, OSError) as exc:
            if self._reconnecting:
                raise BridgeFault("no-device", f"{self.port} failed while reconnecting: {exc}") from exc
            self.reconnect(exc)
            return None

    def reconnect(self, cause: Exception) -> None:
        """Bounded reconnect after the device went away. Success leaves ``rebooted`` set
        (opening resets the board, so it must be re-homed); failure raises ``disconnected``."""
        self.close()
        t0 = time.monotonic()
        last: Exception = cause
        self._reconnecting = True
        try:
            self._reconnect_loop(cause, t0, last)
        finally:
            self._reconnecting = False

    def _reconnect_loop(self, cause: Exception, t0: float, last: Exception) -> None:
        for _ in range(self.reconnect_attempts):
            time.sleep(self.reconnect_delay_s)
            if self.port_finder is not None:
                found = self.port_finder()
                if found:
                    self.port = found
            try:
                self.open()
            except BridgeFault as exc:
                last = exc
                continue
            self.rebooted = True
            return
        raise BridgeFault("disconnected", f"serial device {self.port} went away ({cause}) and did not "
                                          f"come back after {self.reconnect_attempts} attempts in "
                                          f"{time.monotonic() - t0:.1f}s (last error: {last})")


class MakeblockBackend(BaseBackend):
    """The Makeblock arm through the armtwin firmware (see ``bridge/firmware/PROTOCOL.md``).

    ``speed_rpm`` is the servo speed for MOVE, or None (the default) to derive it from the motion:
    the speed of the joints' velocity limits (``ps.velocity``, the safety layer's ramp) through
    the mapping, or of the commanded step per cycle if that is faster, at most
    :data:`MAX_SERVO_RPM`; ``watchdog_ms`` is sent to the firmware at connect (it brakes when no
    valid command arrives in that time). ``wait_limit_s`` (set by the safety layer, None: the
    link's own timeout) bounds how long one read, write or stop waits for the board's reply.
    """

    wait_limit_s: float | None = None

    @property
    def resolution(self) -> np.ndarray:  # pyright: ignore[reportIncompatibleVariableOverride]
        """Whole servo degrees through the mapping (model units per joint)."""
        return np.radians(1.0) * np.abs(np.asarray(self.mapping.scale, dtype=float))

    @property
    def joint_speed(self) -> np.ndarray:
        """The slowest MOVE speed of each servo (``speed_rpm``, else the rpm of the velocity
        limits) through the mapping (model units per second): a lead-screw axis is slow."""
        rpm = self.speed_rpm if self.speed_rpm is not None else min(self.ramp_rpm, MAX_SERVO_RPM)
        return rpm * 2.0 * np.pi / 60.0 * np.abs(np.asarray(self.mapping.scale, dtype=float))

    def __init__(self, ps: Any = None, port: str = "", *, mapping: JointMapping | None = None,
                 speed_rpm: float | None = None, watchdog_ms: int = 500, **link_options):
        if ps is not None and ps.nq != MAKEBLOCK_JOINTS:
            raise BridgeFault("command", f"the makeblock board drives {MAKEBLOCK_JOINTS} joints; {ps.name} has "
                                         f"{ps.nq} ({', '.join(ps.joint_names)}); expected a three-joint robot")
        self.n_joints = MAKEBLOCK_JOINTS
        if mapping is None:
            mapping = JointMapping.from_params(ps) if ps is not None else JointMapping.identity(MAKEBLOCK_JOINTS)
        self.mapping = mapping
        if speed_rpm is not None and not 0 < float(speed_rpm) <= MAX_SERVO_RPM:
            raise BridgeFault("command", f"servo speed must be in (0, {MAX_SERVO_RPM:g}] rpm; got {speed_rpm}")
        self.speed_rpm = None if speed_rpm is None else float(speed_rpm)
        # rpm of the velocity limits on the servos (a prismatic joint through its lead-screw scale)
        self.ramp_rpm = (float(np.max(np.abs(np.asarray(ps.velocity, float) / mapping.scale))) * 60.0 / (2 * np.pi)
                         if ps is not None else 10.0)
        self._last_cmd_deg: np.ndarray | None = None
        self._last_cmd_t = 0.0
        self.watchdog_ms = int(watchdog_ms)
        self.link = SerialLink(port, expect_name="armtwin-mb", **link_options)
        self._last = JointState(0.0, np.zeros(MAKEBLOCK_JOINTS), None, 0, False)
        self._n_read = 0

    def connect(self) -> None:
        self.link.open()
        reply = self.link.request("WDOG", self.watchdog_ms)
        if reply is None or reply.verb != "OK":
            raise BridgeFault("device", f"firmware did not accept the watchdog setting: {reply}")
        self.connected = True

    def _check_reboot(self) -> None:
        if self.link.rebooted:
            raise BridgeFault("rehome", f"the board on {self.link.port} restarted (READY mid-session); "
                                        "its servo targets are lost; bring the arm home (armtwin rehome; in Python "
                                        "backend.rehome()) before moving it again")

    def rehome(self, zero: bool = False) -> None:
        """Acknowledge a firmware restart; with ``zero`` also set the servos' zero here (the arm
        must stand at its home pose)."""
        if zero:
            reply = self.link.request("ZERO")
            if reply is None or reply.verb != "OK":
                raise BridgeFault("device", f"ZERO was not acknowledged: {reply}")
        self.link.rebooted = False

    def _wait(self) -> float | None:
        """The reply timeout of the next request: the link's own, cut to ``wait_limit_s``."""
        if self.wait_limit_s is None:
            return None
        return max(0.0, min(3 * self.link.timeout_s, float(self.wait_limit_s)))

    def read(self) -> JointState:
        """One READ. The angles are measured on the host's clock: the firmware reads the servos
        after the request arrives, so its reported age lies between 0 and the request's round
        trip; any other age (negative: a sample from the future; older than the request) is a
        ``clock`` fault, never a reason to trust the sample longer."""
        sent = self.clock()
        reply = self.link.request("READ", timeout_s=self._wait())
        self._check_reboot()
        now = self.clock()
        if reply is None or reply.verb != "ANG" or len(reply.args) != 4:
            flags = (f"device-error:{reply.args[0]}",) if reply is not None and reply.verb == "ERR" and reply.args else ()
            last = self._last
            return JointState(last.t, last.q, last.dq, last.seq, False, flags)
        try:
            vals = Message(reply.seq, reply.verb, reply.args[:3]).floats(3)
        except ProtocolError:
            last = self._last
            return JointState(last.t, last.q, last.dq, last.seq, False)
        try:
            age_ms = float(reply.args[3])
        except ValueError:
            age_ms = float("nan")
        age_s, window = age_ms / 1000.0, now - sent
        if not 0.0 <= age_s <= window + AGE_SLACK_S:         # also NaN, and text that is no number
            raise BridgeFault("clock", f"the board on {self.link.port} reported an age of {reply.args[3]} ms for angles "
                                       f"it sent in a reply that took {window * 1000:.0f} ms; expected 0.."
                                       f"{(window + AGE_SLACK_S) * 1000:.0f} ms (it reads the servos after the request): "
                                       "the board's clock or firmware is faulty; the arm was stopped")
        q_real = np.radians(vals[:3])
        self._n_read += 1
        state = JointState(now - age_s, self.mapping.to_model(q_real), None, self._n_read, True)
        self._last = state
        return state

    def write(self, q_target: ArrayLike) -> None:
        q = check_command(q_target, MAKEBLOCK_JOINTS)
        self._check_reboot()
        deg = np.degrees(self.mapping.to_real(q))
        reply = self.link.request("MOVE", *[float(d) for d in deg], self._servo_rpm(deg), timeout_s=self._wait())
        self._check_reboot()
        if reply is not None and reply.verb == "ERR":
            raise BridgeFault("device", f"firmware rejected MOVE {deg.round(1).tolist()} deg: "
                                        f"{' '.join(reply.args)}")

    def _servo_rpm(self, deg) -> float:
        """The MOVE speed for servo targets ``deg`` (see the class docstring)."""
        now = time.monotonic()
        prev, dt = self._last_cmd_deg, now - self._last_cmd_t
        self._last_cmd_deg, self._last_cmd_t = np.array(deg, dtype=float), now
        if self.speed_rpm is not None:
            return self.speed_rpm
        rpm = self.ramp_rpm
        if prev is not None and dt > 0:
            rpm = max(rpm, 1.25 * float(np.max(np.abs(deg - prev))) / max(dt, 0.005) / 6.0)
        return float(np.clip(round(rpm, 2), 1.0, MAX_SERVO_RPM))

    def stop(self) -> None:
        if self.link.ser is not None:
            try:
                self.link.request("BRAKE", timeout_s=self._wait())
            except BridgeFault:
                pass

    def close(self) -> None:
        self.link.close()
        self.connected = False
