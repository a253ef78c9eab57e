"""The safety layer that sits above every backend.

:class:`SafeArm` rejects commands that are non-finite or of the wrong length, clamps them to
the model's joint limits, limits the per-cycle step, checks the twin for a predicted collision
before sending, and watches the feedback: too old, missing ``max_missed`` times in a row, a
frozen sequence number, non-finite joints in a sample marked valid, an M-stop or a
position-limit flag from the device, or a tracking error past tolerance -> the arm is stopped
(hold / brake) and a :class:`BridgeFault` says why. Any other exception (including Ctrl-C and
SIGTERM) also stops the arm before it propagates.

**The feedback deadline.** Every valid sample measured at ``t`` is good until
``t + stale_after_s``, where ``t`` is read on the host's own clock (``backend.clock()``): a
device can only make a sample older than its arrival, never younger. A sample that claims to be
measured after it arrived (a negative device age: a lying or wrong device clock), at a time that
is not finite, or before the sample it follows, is itself a fault (``clock``,
:func:`check_sample_time`), so no claim of a device extends the deadline. Past that deadline
no command is sent: the next read or command stops the arm and raises. A backend that waits for its device (the Makeblock link) has an attribute
``wait_limit_s``, which the safety layer sets before every call to the time left until the
deadline (one cycle for the stop command), so a garbled or silent link cannot hold a call past
it: the arm is stopped within ``stale_after_s`` plus one cycle of the last valid sample. A fault
is latched: the :class:`SafeArm` sends no further motion command until :meth:`SafeArm.clear_fault`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

import contextlib
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .backend import JointState, check_command
from .errors import BridgeFault

if TYPE_CHECKING:
    from armtwin.twin import Twin

    from .correcting import TwinSwap


#: s: how far past the host's clock a sample's measurement time may lie (a device clock counting
#: whole milliseconds, a backend clock read a moment before the host's); later, it claims the future
FUTURE_SLACK_S = 0.002
#: s: how far a sample's measurement time may lie before the one it follows (a device age counted
#: in whole milliseconds, a read that took a little longer than the one before); farther, its clock
#: jumped back
BACK_SLACK_S = 0.02


def check_sample_time(state: JointState, now: float, previous_t: float | None = None,
                      *, slack_s: float = FUTURE_SLACK_S, back_slack_s: float = BACK_SLACK_S) -> None:
    """Raise ``BridgeFault('clock')`` unless a valid sample's measurement time ``state.t`` is a
    finite time of the host's clock at most ``now`` (plus ``slack_s``) and not before the valid
    sample before it (``previous_t``, within ``back_slack_s``). An age reported by a device can make a
    sample older than its arrival, never younger: the staleness deadline is measured from
    ``min(t, now)`` on the host's clock."""
    t = float(state.t)
    if not math.isfinite(t):
        raise BridgeFault("clock", f"a sample was reported measured at t={t!r}; expected a finite time on the "
                                   "host's clock (the device's clock or its reported age is broken)")
    if t > now + slack_s:
        raise BridgeFault("clock", f"a sample claims to be measured {(t - now) * 1000:.0f} ms in the future (a "
                                   f"device age of {(now - t) * 1000:.0f} ms); expected an age >= 0 on the host's "
                                   "clock: the device's clock or its reported age is wrong")
    if previous_t is not None and t < previous_t - back_slack_s:
        raise BridgeFault("clock", f"a sample claims to be measured {(previous_t - t) * 1000:.0f} ms before the one "
                                   "it follows; expected measurement times that never go back (the device's "
                                   "clock jumped or its reported age is wrong)")


def _per_joint(value, n: int, what: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise BridgeFault("command", f"{what} must be > 0 per joint; got {arr.tolist()}")
    return arr


@dataclass
class SafetyStats:
    """Counters of what the safety layer did (for reports and tests)."""

    commands: int = 0
    clamped: int = 0           # commands moved inside the joint limits
    step_limited: int = 0      # commands shortened to max_step
    missed: int = 0            # invalid feedback samples seen
    #: the largest |measured - commanded| seen per joint (sized to the robot's joints by SafeArm)
    max_tracking_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    faults: list = field(default_factory=list)


class SafeArm:
    """A backend wrapped in the safety checks, moving in model joints of ``twin.params`` (any
    number of joints: the robot's).

    ``max_step`` (per joint, per cycle; default: the velocity limit times the cycle time),
    ``stale_after_s`` (oldest acceptable feedback), ``max_missed`` (consecutive invalid or
    repeated samples tolerated), ``tracking_tol`` (per joint |measured - commanded|; default
    the parameter set's ``limits.tracking``, else 5 % of the joint's range; never below 5 steps of
    the ramp). ``on_state(state, q_cmd)`` is called every cycle (mirroring while moving); it must
    not block.
    """

    def __init__(self, backend: Any, twin: "Twin | TwinSwap", *, max_step: ArrayLike | None = None, stale_after_s: float = 0.25, max_missed: int = 5,
                 tracking_tol: ArrayLike | None = None, rate_hz: float | None = None, check_collision: bool = True,
                 on_state: Callable[..., Any] | None = None):
        self.backend = backend
        self.twin = twin
        self.ps = twin.params
        self.rate_hz = float(rate_hz or getattr(backend, "rate_hz", 100.0))
        self.period = 1.0 / self.rate_hz
        n = self.ps.nq
        #: the number of joints commanded (the robot's)
        self.n_joints = n
        self.max_step = _per_joint(self.ps.velocity * self.period if max_step is None else max_step, n, "max_step")
        span = self.ps.upper - self.ps.lower
        # the parameter set's tolerance is the error allowed at rest; a moving arm lags its ramped
        # command by a few cycles, so the limit is never below five steps of the ramp
        static = getattr(self.ps, "tracking", None)
        default_tol = np.maximum(0.05 * span if static is None else static, 5 * self.max_step)
        self.tracking_tol = _per_joint(default_tol if tracking_tol is None else tracking_tol, n, "tracking_tol")
        if not stale_after_s > 0 or int(max_missed) < 1:
            raise BridgeFault("command", "stale_after_s must be > 0 and max_missed >= 1")
        self.stale_after_s = float(stale_after_s)
        self.max_missed = int(max_missed)
        self.check_collision = check_collision
        self.on_state = on_state
        self.stats = SafetyStats(max_tracking_error=np.zeros(n))
        self.q_cmd: np.ndarray | None = None
        self.last: JointState | None = None
        self._missed = 0
        self._seq_since = 0.0
        self._last_seq: int | None = None
        self._deadline: float | None = None    # backend clock time the last valid sample goes stale
        self._last_t: float | None = None      # when the last valid sample was measured (host clock)
        self._moving = False                   # inside move_to / follow: the deadline applies to reads
        self.fault: str | None = None          # the latched fault kind, if any
        if not getattr(backend, "connected", True):
            backend.connect()

    # --- faults ------------------------------------------------------------------------------
    def _fault(self, kind: str, message: str):
        self.fault = kind
        self.stop()
        self.stats.faults.append(kind)
        raise BridgeFault(kind, message)

    def clear_fault(self) -> None:
        """Re-arm after a fault (the cause has been dealt with): commands start again from fresh
        feedback."""
        self.fault = None
        self.q_cmd = None
        self.last = None
        self._deadline = None
        self._last_t = None
        self._missed = 0
        self._last_seq = None

    def stop(self) -> None:
        """Stop the arm (hold or brake, as the backend does it) without waiting for the device to
        acknowledge (the backend's own stop when it closes waits); never raises."""
        try:
            with self._waiting_at_most(0.0):
                self.backend.stop()
        except Exception:
            pass

    @contextlib.contextmanager
    def _waiting_at_most(self, seconds: float | None):
        """Bound how long the backend's next call may wait for its device (``wait_limit_s``)."""
        if not hasattr(self.backend, "wait_limit_s"):
            yield
            return
        old = self.backend.wait_limit_s
        self.backend.wait_limit_s = None if seconds is None else max(0.0, float(seconds))
        try:
            yield
        finally:
            self.backend.wait_limit_s = old

    def _time_left(self) -> float | None:
        """Seconds until the feedback deadline (None before the first valid sample)."""
        return None if self._deadline is None else self._deadline - self.backend.clock()

    def _expired(self) -> bool:
        left = self._time_left()
        return left is not None and left < 0

    def _check_deadline(self, before: str) -> None:
        """Past the feedback deadline, one more read (waiting one cycle at most) may bring a fresh
        sample (the loop was late, not the feedback); otherwise the arm stops."""
        if not self._expired():
            return
        state = self._read(self.period)
        if state.valid and not self._expired():
            return
        last_t = self._last_t if self._last_t is not None else self.backend.clock()
        waited = self.backend.clock() - last_t
        self._fault("timeout", f"no valid feedback for {waited * 1000:.0f} ms (allowed "
                               f"{self.stale_after_s * 1000:.0f} ms); the arm was stopped before {before}")

    # --- feedback ----------------------------------------------------------------------------
    def read(self) -> JointState:
        """One feedback sample, checked. Returns it (possibly invalid while misses are tolerated).
        During a motion, a read past the feedback deadline stops the arm unless it brings a fresh
        sample within one cycle."""
        if self._moving and self._expired():
            self._check_deadline("reading again")       # raises unless a fresh sample came
            if self.last is not None:
                return self.last
        return self._read(self._time_left() if self._moving else None)

    def _read(self, wait_s: float | None) -> JointState:
        try:
            with self._waiting_at_most(wait_s):
                state = self.backend.read()
        except BridgeFault as exc:
            self.fault = exc.kind
            self.stop()
            self.stats.faults.append(exc.kind)
            raise
        if "mstop" in state.flags:
            self._fault("mstop", "the M-stop is pressed; release it and re-run")
        if "position-limit" in state.flags:
            self._fault("limit", f"the device reports a joint beyond its position limits at q={state.q.round(4).tolist()}")
        if not state.valid:
            self._missed += 1
            self.stats.missed += 1
            if self._missed > self.max_missed:
                self._fault("timeout", f"no valid feedback for {self._missed} cycles "
                                       f"(allowed {self.max_missed}); expected one sample per cycle")
            return state
        if not np.all(np.isfinite(np.asarray(state.q, dtype=float))):
            self._fault("feedback", f"the backend marked a sample valid whose joints are not finite "
                                    f"({np.asarray(state.q, dtype=float).tolist()}); expected finite joint values")
        self._missed = 0
        now = self.backend.clock()
        try:
            check_sample_time(state, now, None if self.last is None else float(self.last.t))
        except BridgeFault as exc:
            self._fault(exc.kind, str(exc).split(": ", 1)[1])
        if state.stale(now, self.stale_after_s):
            self._fault("stale", f"feedback is {state.age(now) * 1000:.0f} ms old; "
                                 f"allowed {self.stale_after_s * 1000:.0f} ms")
        if self._last_seq is not None and state.seq == self._last_seq:
            # frozen = no new sample for more than max_missed cycles of the backend's time
            # (reading twice within one cycle legitimately repeats a sample)
            stuck_s = now - self._seq_since
            if stuck_s > (self.max_missed + 0.5) * self.period:
                self._fault("frozen", f"feedback sequence number stuck at {state.seq} for "
                                      f"{stuck_s * 1000:.0f} ms (allowed {self.max_missed} cycles)")
        else:
            self._seq_since = now
        self._last_seq = state.seq
        measured = min(float(state.t), now)        # on the host's clock: never younger than its arrival
        self._last_t = measured if self._last_t is None else max(self._last_t, measured)
        self._deadline = self._last_t + self.stale_after_s
        self.last = state
        return state

    def _fresh_state(self) -> JointState:
        """Read until one valid sample arrives (within the missed-sample budget)."""
        while True:
            t0 = self.backend.clock()
            state = self.read()
            if state.valid:
                return state
            self.backend.sleep(self.period - (self.backend.clock() - t0))

    # --- commands ----------------------------------------------------------------------------
    def sanitize(self, q: ArrayLike) -> np.ndarray:
        """Reject (wrong length, non-finite) or clamp a target to the joint limits."""
        q = check_command(q, self.n_joints)
        clamped = np.clip(q, self.ps.lower, self.ps.upper)
        if np.any(clamped != q):
            self.stats.clamped += 1
        return clamped

    def command(self, q_target: ArrayLike) -> np.ndarray:
        """Send one cycle's command towards ``q_target``: sanitized, step-limited from the last
        command, collision-checked on the twin. Returns what was sent. Nothing is sent after a
        fault (latched) or past the feedback deadline."""
        if self.fault is not None:
            raise BridgeFault(self.fault, "the arm was stopped after this fault; no command is sent until "
                                          "clear_fault()")
        target = self.sanitize(q_target)
        if self.q_cmd is None:
            self.q_cmd = (self.last or self._fresh_state()).q.copy()
            self.q_cmd = np.clip(self.q_cmd, self.ps.lower, self.ps.upper)
        step = target - self.q_cmd
        ratio = np.max(np.abs(step) / self.max_step)
        if ratio > 1.0:
            step = step / ratio
            self.stats.step_limited += 1
        q_send = self.q_cmd + step
        if self.check_collision and self.twin.in_collision(q_send):
            pairs = self.twin.contacts(q_send)
            self._fault("collision", f"the twin predicts a collision {pairs} at q={q_send.round(4).tolist()}; "
                                     "motion aborted")
        self._check_deadline("sending a command")
        try:
            with self._waiting_at_most(self._time_left()):
                self.backend.write(q_send)
        except BridgeFault as exc:
            self.fault = exc.kind
            self.stop()
            self.stats.faults.append(exc.kind)
            raise
        self.q_cmd = q_send
        self.stats.commands += 1
        return q_send

    def _check_tracking(self, state: JointState) -> None:
        if not state.valid or self.q_cmd is None:
            return
        err = np.abs(state.q - self.q_cmd)
        self.stats.max_tracking_error = np.maximum(self.stats.max_tracking_error, err)
        bad = np.nonzero(err > self.tracking_tol)[0]
        if bad.size:
            j = int(bad[0])
            self._fault("tracking", f"joint {j + 1} ({self.ps.joint_names[j]}) is {err[j]:.4g} from its command "
                                    f"(tolerance {self.tracking_tol[j]:.4g}); motion aborted")

    # --- motions -----------------------------------------------------------------------------
    def motion_seconds(self, start, waypoints) -> float:
        """How long the arm takes from ``start`` through ``waypoints``: per segment, the slowest
        joint at the slower of the ramp (``max_step`` per cycle) and the device's own speed
        (``backend.joint_speed``, e.g. a Makeblock lead-screw axis)."""
        speed = self.max_step / self.period
        device = getattr(self.backend, "joint_speed", None)
        if device is not None:
            speed = np.minimum(speed, np.broadcast_to(np.abs(np.asarray(device, dtype=float)), speed.shape))
        pts = np.vstack([np.asarray(start, dtype=float).reshape(1, -1), np.asarray(waypoints, dtype=float)])
        return float(np.sum(np.max(np.abs(np.diff(pts, axis=0)) / np.maximum(speed, 1e-12), axis=1)))

    def motion_budget(self, start, waypoints) -> float:
        """The settling deadline of a motion: twice :meth:`motion_seconds` plus 5 s."""
        return 2.0 * self.motion_seconds(start, waypoints) + 5.0

    def _joints_text(self, v) -> str:
        """Joint values with units: rad to 4 decimals, a prismatic joint in mm to 0.1 mm."""
        units = self.ps.units
        return "(" + ", ".join(f"{1000 * x:.1f} mm" if units[j] == "m" else f"{x:.4f} rad"
                               for j, x in enumerate(np.asarray(v, dtype=float))) + ")"

    def _drive(self, waypoints, settle_tol, timeout_s: float | None) -> JointState:
        waypoints = [self.sanitize(w) for w in waypoints]
        if not waypoints:
            raise BridgeFault("command", "a path needs at least one joint state")
        tol = self.settle_floor(_per_joint(settle_tol, self.n_joints, "settle_tol"))
        clock, sleep = self.backend.clock, self.backend.sleep
        t_start = clock()
        i, settled, cycles = 0, 0, 0
        self._deadline = None          # a motion starts from fresh feedback, whatever came before
        self._last_t = None
        self._moving = True
        try:
            state = self._fresh_state()
            if timeout_s is None:       # from where the arm really is, at the speed it really moves
                timeout_s = self.motion_budget(state.q, waypoints)
            while True:
                t0 = clock()
                # the budget in time (the device moves in real time) and in cycles (the ramp moves
                # max_step per cycle: a loaded machine's slower cycles must not eat the budget)
                if t0 - t_start > timeout_s and cycles * self.period > timeout_s:
                    err = np.abs(state.q - waypoints[-1])
                    self._fault("settle", f"did not reach {self._joints_text(waypoints[-1])} within "
                                          f"{timeout_s:.1f} s (error {self._joints_text(err)}, tolerance "
                                          f"{self._joints_text(tol)})")
                q_sent = self.command(waypoints[i])
                if i < len(waypoints) - 1 and np.allclose(q_sent, waypoints[i]):
                    i += 1
                state = self.read()
                self._check_tracking(state)
                if self.on_state is not None:
                    self.on_state(state, q_sent)
                if (i == len(waypoints) - 1 and state.valid and np.allclose(q_sent, waypoints[-1])
                        and np.all(np.abs(state.q - waypoints[-1]) <= tol)):
                    settled += 1
                    if settled >= 2:
                        return state
                else:
                    settled = 0
                cycles += 1
                sleep(self.period - (clock() - t0))
        except BridgeFault:
            raise
        except BaseException:
            self.stop()           # Ctrl-C, SIGTERM or a bug: the arm stops first
            raise
        finally:
            self._moving = False

    def settle_floor(self, tol: ArrayLike) -> np.ndarray:
        """``tol`` per joint, raised to what the device can settle to: a device that commands and
        reports in steps (``backend.resolution``: whole degrees on a Makeblock servo) stops up to
        half a step from a target between steps, so no joint is asked to come closer than 0.6 of
        a step."""
        tol = np.broadcast_to(np.asarray(tol, dtype=float), (self.n_joints,)).copy()
        res = getattr(self.backend, "resolution", None)
        return tol if res is None else np.maximum(tol, 0.6 * np.asarray(res, dtype=float))

    def move_to(self, q: ArrayLike, *, settle_tol: "float | np.ndarray" = 0.01, timeout_s: float | None = None) -> JointState:
        """Move to ``q`` (ramped at ``max_step`` per cycle) and wait until every joint is within
        ``settle_tol`` for two samples. Returns the settled joint state. ``timeout_s`` defaults
        to :meth:`motion_budget` from the arm's state when the motion starts."""
        return self._drive([q], settle_tol, timeout_s)

    def follow(self, path_q: ArrayLike, *, settle_tol: "float | np.ndarray" = 0.01,
               timeout_s: float | None = None) -> JointState:
        """Stream a joint path (N, nq) through the ramp without stopping at the waypoints, then
        settle at the last one. ``timeout_s`` defaults to :meth:`motion_budget`: twice the
        path's duration from the arm's state when the motion starts (not the path's first point:
        the arm may stand elsewhere), each joint at the slower of the ramp and the device's own
        speed, plus 5 s."""
        path = np.asarray(path_q, dtype=float)
        n = self.n_joints
        if path.ndim != 2 or path.shape[1] != n:
            raise BridgeFault("command", f"a joint path must have shape (N, {n}); got {path.shape}")
        return self._drive(list(path), settle_tol, timeout_s)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
