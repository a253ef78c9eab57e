"""The simulated arm: a second PyBullet :class:`~armtwin.twin.Twin` built from the *true*
parameter set (which may differ from the model the operator's twin uses), with a joint
position controller at ``rate_hz`` limited by the true robot's velocity limits, feedback
noise and latency, noisy TCP measurements and fault-injection knobs.

Time is the backend's own clock: wall time (``realtime=True``) or a virtual clock
(``realtime=False``) that only advances when a caller sleeps through :meth:`SimBackend.sleep`
- so the safety layer, the mirror loop and the demo run many moves far faster than real
time with identical results for a given seed.
"""
from __future__ import annotations

import collections
import time
from dataclasses import dataclass

import numpy as np

from .backend import BaseBackend, JointState, check_command
from .errors import BridgeFault


@dataclass
class SimFaults:
    """Fault-injection knobs; change them at any time (``backend.faults.drop_feedback = True``).

    ``no_device``: connect() fails as if nothing were plugged in. ``drop_feedback``: read()
    returns invalid samples (no fresh feedback). ``freeze_seq``: read() repeats the last sample
    and its sequence number, like a hung driver. ``disconnect_after``: the N-th read / write /
    measure call after connect raises ``disconnected``. ``feedback_offset``: added to the
    reported joints (a mis-zeroed encoder). ``stall_joint``: that joint (0-based) stops moving.
    """

    no_device: bool = False
    drop_feedback: bool = False
    freeze_seq: bool = False
    disconnect_after: int | None = None
    feedback_offset: np.ndarray | None = None
    stall_joint: int | None = None


class SimBackend(BaseBackend):
    """A simulated arm with the true parameter set ``true_ps`` in ``scene``."""

    def __init__(self, true_ps, scene=None, *, rate_hz: float = 100.0, feedback_noise: float = 0.0,
                 tcp_noise: float = 0.001, latency_s: float = 0.0, seed=None, faults: SimFaults | dict | None = None,
                 realtime: bool = True, initial_q=None):
        if not rate_hz > 0:
            raise BridgeFault("command", f"rate_hz must be > 0; got {rate_hz}")
        if feedback_noise < 0 or tcp_noise < 0 or latency_s < 0:
            raise BridgeFault("command", "feedback_noise, tcp_noise and latency_s must be >= 0")
        self.true_ps = true_ps
        self.scene = scene
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.feedback_noise = float(feedback_noise)
        self.tcp_noise = float(tcp_noise)
        self.latency_s = float(latency_s)
        self.rng = np.random.default_rng(seed)
        self.faults = faults if isinstance(faults, SimFaults) else SimFaults(**(faults or {}))
        self.realtime = bool(realtime)
        q0 = np.zeros(3) if initial_q is None else np.asarray(initial_q, dtype=float)
        self._q0 = np.clip(q0, true_ps.lower, true_ps.upper)
        self.twin = None
        self.written: collections.deque = collections.deque(maxlen=100_000)   # (t, q_target) sent
        self.n_stops = 0
        self._calls = 0
        self._t0 = 0.0
        self._vt = 0.0

    # --- clock ---------------------------------------------------------------------------------
    def clock(self) -> float:
        return time.monotonic() - self._t0 if self.realtime else self._vt

    def sleep(self, dt: float) -> None:
        if dt <= 0:
            return
        if self.realtime:
            time.sleep(dt)
        else:
            self._vt += dt

    # --- life cycle ----------------------------------------------------------------------------
    def connect(self) -> None:
        if self.faults.no_device:
            raise BridgeFault("no-device", "simulated arm not present (fault injection: no_device); "
                                           "expected a connected arm")
        from armtwin.twin import Twin

        if self.twin is None:
            self.twin = Twin(self.true_ps, self.scene)
        self._t0 = time.monotonic()
        self._vt = 0.0
        self._k = 0                                  # last integrated controller tick
        self._q = self._q0.copy()
        self._target = self._q.copy()
        lag = int(np.ceil(self.latency_s * self.rate_hz)) + 4
        self._hist: collections.deque = collections.deque(maxlen=lag)   # (k, q_true, q_measured)
        self._record()
        self._last: JointState | None = None
        self._calls = 0
        self.connected = True

    def close(self) -> None:
        if self.twin is not None:
            self.twin.close()
            self.twin = None
        self.connected = False

    # --- the controller ------------------------------------------------------------------------
    def _record(self) -> None:
        meas = self._q.copy()
        if self.feedback_noise:
            meas = meas + self.rng.normal(0.0, self.feedback_noise, 3)
        self._hist.append((self._k, self._q.copy(), meas))

    def _advance(self) -> None:
        k_now = int(np.floor(self.clock() * self.rate_hz + 1e-6))
        if k_now - self._k > 100_000:               # a huge gap: jump (the arm has long settled)
            self._k = k_now - 1000
        step = self.true_ps.velocity * self.period
        while self._k < k_now:
            move = np.clip(self._target - self._q, -step, step)
            if self.faults.stall_joint is not None:
                move[self.faults.stall_joint] = 0.0
            self._q = np.clip(self._q + move, self.true_ps.lower, self.true_ps.upper)
            self._k += 1
            self._record()

    def _count_call(self) -> None:
        if not self.connected:
            raise BridgeFault("disconnected", "simulated arm is not connected; call connect() first")
        self._calls += 1
        n = self.faults.disconnect_after
        if n is not None and self._calls >= n:
            self.connected = False
            raise BridgeFault("disconnected", f"simulated arm went away after {self._calls} calls "
                                              "(fault injection: disconnect_after)")

    # --- backend protocol ----------------------------------------------------------------------
    def read(self) -> JointState:
        self._count_call()
        self._advance()
        last = self._last
        if self.faults.drop_feedback and last is not None:
            return JointState(last.t, last.q, last.dq, last.seq, False)
        if self.faults.freeze_seq and last is not None:
            return last
        k_fb = int(np.floor((self.clock() - self.latency_s) * self.rate_hz + 1e-6))
        sample = self._hist[0]
        for entry in self._hist:
            if entry[0] <= k_fb:
                sample = entry
        k, q_true, meas = sample
        prev = next((e for e in self._hist if e[0] == k - 1), None)
        dq = (q_true - prev[1]) * self.rate_hz if prev is not None else np.zeros(3)
        if self.faults.feedback_offset is not None:
            meas = meas + np.asarray(self.faults.feedback_offset, dtype=float)
        state = JointState(k * self.period, meas.copy(), dq, k + 1, True)
        self._last = state
        return state

    def write(self, q_target) -> None:
        q = check_command(q_target)
        self._count_call()
        self._advance()
        self._target = np.clip(q, self.true_ps.lower, self.true_ps.upper)
        self.written.append((self.clock(), q.copy()))

    def stop(self) -> None:
        """Hold: the target becomes the current true position."""
        if self.connected:
            self._advance()
            self._target = self._q.copy()
            self.n_stops += 1

    # --- ground truth --------------------------------------------------------------------------
    @property
    def q_true(self) -> np.ndarray:
        """The true joint state now (no noise, no latency)."""
        self._advance()
        return self._q.copy()

    def true_tcp(self) -> np.ndarray:
        """The true TCP now, from the true robot's PyBullet twin."""
        return self.twin.tcp(self.q_true)

    def measure_tcp(self) -> np.ndarray:
        """A TCP measurement: the true TCP plus isotropic Gaussian noise (``tcp_noise`` m)."""
        self._count_call()
        xyz = self.true_tcp()
        if self.tcp_noise:
            xyz = xyz + self.rng.normal(0.0, self.tcp_noise, 3)
        return xyz
