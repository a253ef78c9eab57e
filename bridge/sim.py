"""The simulated arm: a second PyBullet :class:`~armtwin.twin.Twin` built from the *true*
robot (a parameter set, or a URDF robot of the same chain whose origins differ: ``--true-urdf``;
either may differ from the model the operator's twin uses), with a joint position controller at
``rate_hz`` limited by the true robot's velocity limits, feedback noise and latency, noisy TCP
measurements and fault-injection knobs.

Time is the backend's own clock: wall time (``realtime=True``) or a virtual clock
(``realtime=False``) that only advances when a caller sleeps through :meth:`SimBackend.sleep`
- so the safety layer, the mirror loop and the demo run many moves far faster than real
time with identical results for a given seed.

The tracker (:meth:`SimBackend.measure_tcp`, :meth:`SimBackend.measure_tcp_stamped`;
:class:`armtwin.bridge.tcp_source.SimTracker` polls it at a rate) adds Gaussian noise
(``tcp_noise``), glitches (``faults.tcp_glitch_rate``: the fraction of measurements off by
``faults.tcp_glitch_size`` m in a random direction) and follows a ``drift`` of the true lengths
(``"l3=+0.001/60"``: l3 grows by 1 mm per 60 s of the backend's clock from connect; a URDF
robot drifts in its origin translations, ``"joint2.origin.z=+0.001/60"``), applied to the true
arm's kinematics exactly (the TCP is affine in the lengths: the PyBullet TCP plus
``fk(q, p(t)) - fk(q, p(0))``); the true arm's collision shapes keep their lengths.

``motion="sweep"`` makes the arm follow a scripted, collision-free motion about its home pose
until the first command arrives (:func:`sweep_motion`), so mirroring a simulated arm shows
something; the gripper of the simulated arm is :class:`armtwin.bridge.gripper.SimGripper`.
"""
from __future__ import annotations

import collections
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from armtwin.errors import ArmtwinError
from armtwin.values import finite

from .backend import BaseBackend, JointState, check_command
from .errors import BridgeFault

if TYPE_CHECKING:
    from armtwin.twin import Twin

#: m/s: the fastest drift of a length the simulated arm accepts
MAX_DRIFT_M_PER_S = 0.01


def parse_drift(spec: Any, names: Sequence[str]) -> dict[str, float]:
    """Drift rates (m/s) by length name from ``"l3=+0.001/60"`` (metres per seconds; several
    comma-separated; ``"l3=+0.00002"``: per second) or a mapping name -> m/s. ``names``: the
    robot's length names."""
    names = tuple(names)
    expected = (f"expected NAME=METRES/SECONDS (l3=+0.001/60: l3 grows by 1 mm per minute), NAME one of "
                f"{', '.join(names)}, at most {MAX_DRIFT_M_PER_S:g} m/s")
    if spec is None or spec == "":
        return {}
    if hasattr(spec, "items"):
        items = [(str(k), v) for k, v in spec.items()]
    else:
        items = []
        for part in str(spec).split(","):
            name, sep, value = part.strip().partition("=")
            if not sep:
                raise ArmtwinError(f"drift {part.strip()!r}: {expected}")
            num, slash, den = value.partition("/")
            try:
                rate = finite(num.strip(), "drift") / (finite(den.strip(), "drift", positive=True) if slash else 1.0)
            except ArmtwinError:
                raise ArmtwinError(f"drift {part.strip()!r}: {expected}") from None
            items.append((name.strip(), rate))
    out: dict[str, float] = {}
    for name, value in items:
        try:
            rate = finite(value, "drift")
        except ArmtwinError:
            raise ArmtwinError(f"drift of {name!r} is {value!r}: {expected}") from None
        if name not in names or name in out or abs(rate) > MAX_DRIFT_M_PER_S:
            raise ArmtwinError(f"drift {name}={rate:g} m/s: {expected}" + (" (given twice)" if name in out else ""))
        out[name] = rate
    return out


#: what a simulated arm takes: feedback noise (the device's joint units), TCP noise (m), feedback
#: latency (s) and controller rate (Hz)
MAX_FEEDBACK_NOISE, MAX_TCP_NOISE_M, MAX_LATENCY_S, MAX_RATE_HZ = 1.0, 1.0, 10.0, 10_000.0


@dataclass
class SimFaults:
    """Fault-injection knobs; change them at any time (``backend.faults.drop_feedback = True``).

    ``no_device``: connect() fails as if nothing were plugged in. ``drop_feedback``: read()
    returns invalid samples (no fresh feedback). ``freeze_seq``: read() repeats the last sample
    and its sequence number, like a hung driver. ``disconnect_after``: the N-th read / write /
    measure call after connect raises ``disconnected``. ``feedback_offset``: added to the
    reported joints (a mis-zeroed encoder). ``stall_joint``: that joint (0-based) stops moving.
    ``time_offset_s``: added to every sample's measurement time, as a device clock that runs ahead
    (> 0: samples that claim the future; NaN: a broken clock) or behind (< 0: old samples).
    ``tcp_glitch_rate``: the fraction of TCP measurements that are glitches (a tracker losing its
    marker), each ``tcp_glitch_size`` m off in a random direction.
    """

    no_device: bool = False
    drop_feedback: bool = False
    freeze_seq: bool = False
    disconnect_after: int | None = None
    feedback_offset: np.ndarray | None = None
    stall_joint: int | None = None
    time_offset_s: float = 0.0
    tcp_glitch_rate: float = 0.0
    tcp_glitch_size: float = 0.05


class SimBackend(BaseBackend):
    """A simulated arm with the true parameter set ``true_ps`` in ``scene``. ``feedback_noise``
    is the std of the joint feedback in the device's joint units (servo radians), seen in the
    model through ``true_ps``'s mapping scale (a lead-screw axis: metres)."""

    def __init__(self, true_ps: Any, scene: Any = None, *, rate_hz: float = 100.0, feedback_noise: float = 0.0,
                 tcp_noise: float = 0.001, latency_s: float = 0.0, seed: int | None = None, faults: SimFaults | dict | None = None,
                 realtime: bool = True, initial_q: ArrayLike | None = None, motion: str | None = None, drift: Any = None):
        if not rate_hz > 0:
            raise BridgeFault("command", f"rate_hz must be > 0; got {rate_hz}")
        for what, value, top in (("feedback_noise", feedback_noise, MAX_FEEDBACK_NOISE),
                                 ("tcp_noise", tcp_noise, MAX_TCP_NOISE_M), ("latency_s", latency_s, MAX_LATENCY_S)):
            if not 0 <= value <= top:
                raise BridgeFault("command", f"{what} must be 0..{top:g}; got {value}")
        if not rate_hz <= MAX_RATE_HZ:
            raise BridgeFault("command", f"rate_hz must be at most {MAX_RATE_HZ:g}; got {rate_hz}")
        self.true_ps = true_ps
        self.scene = scene
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.feedback_noise = float(feedback_noise)
        self.tcp_noise = float(tcp_noise)
        self.latency_s = float(latency_s)
        self.rng = np.random.default_rng(seed)
        self.faults = faults if isinstance(faults, SimFaults) else SimFaults(**(faults or {}))
        self.n_joints = int(true_ps.nq)
        family = getattr(true_ps, "family", None)
        #: what may drift: a family's lengths, a URDF robot's origin translations (model quantities)
        self.drift_names = tuple(family.param_names) if family is not None else \
            tuple(true_ps.model().parameter_names(offsets=False))
        #: m/s by length name: the true arm's lengths change at these rates (:func:`parse_drift`)
        self.drift = parse_drift(drift, self.drift_names)
        self._drift_rates = np.array([self.drift.get(k, 0.0) for k in self.drift_names])
        self._p0 = np.asarray(true_ps.p, dtype=float) if family is not None else \
            np.array([true_ps.model().parameter(k) for k in self.drift_names])
        self.n_tcp_glitches = 0
        #: time stamps (the measured state's tick) of the glitched TCP measurements, newest last
        self.tcp_glitch_times: collections.deque = collections.deque(maxlen=100_000)
        self.realtime = bool(realtime)
        if motion not in (None, "none", "sweep"):
            raise BridgeFault("command", f"unknown scripted motion {motion!r}; expected 'sweep' or 'none'")
        self.motion = None if motion in (None, "none") else motion
        self._script = None
        q0 = np.zeros(self.n_joints) if initial_q is None else np.asarray(initial_q, dtype=float)
        self._q0 = np.clip(q0, true_ps.lower, true_ps.upper)
        self.twin: "Twin | None" = None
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
        if self.motion is not None and self._script is None:
            self._script = sweep_motion(self.twin, self._q0)
        self._scripted = self._script is not None       # until the first command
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
            # the noise is in the device's joint units (servo radians), seen through the mapping
            meas = meas + self.rng.normal(0.0, self.feedback_noise, self.n_joints) * np.abs(self.true_ps.mapping_scale)
        self._hist.append((self._k, self._q.copy(), meas))

    def _advance(self) -> None:
        k_now = int(np.floor(self.clock() * self.rate_hz + 1e-6))
        if k_now - self._k > 100_000:               # a huge gap: jump (the arm has long settled)
            self._k = k_now - 1000
        step = self.true_ps.velocity * self.period
        while self._k < k_now:
            if self._scripted and self._script is not None:
                self._target = self._script(self._k * self.period)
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
        dq = (q_true - prev[1]) * self.rate_hz if prev is not None else np.zeros(self.n_joints)
        if self.faults.feedback_offset is not None:
            meas = meas + np.asarray(self.faults.feedback_offset, dtype=float)
        state = JointState(k * self.period + float(self.faults.time_offset_s), meas.copy(), dq, k + 1, True)
        self._last = state
        return state

    def write(self, q_target: ArrayLike) -> None:
        q = check_command(q_target, self.n_joints)
        self._count_call()
        self._advance()
        self._scripted = False
        self._target = np.clip(q, self.true_ps.lower, self.true_ps.upper)
        self.written.append((self.clock(), q.copy()))

    def stop(self) -> None:
        """Hold: the target becomes the current true position."""
        if self.connected:
            self._advance()
            self._scripted = False
            self._target = self._q.copy()
            self.n_stops += 1

    # --- ground truth --------------------------------------------------------------------------
    @property
    def q_true(self) -> np.ndarray:
        """The true joint state now (no noise, no latency)."""
        self._advance()
        return self._q.copy()

    def true_lengths(self, t: float | None = None) -> dict[str, float]:
        """The true arm's lengths at time ``t`` of the backend's clock (default now): the true
        parameter set's plus the drift."""
        tt = self.clock() if t is None else float(t)
        p = self._p0 + self._drift_rates * tt
        return dict(zip(self.drift_names, map(float, p)))

    def _true_tcp_at(self, q: np.ndarray, t: float) -> np.ndarray:
        if self.twin is None:
            raise BridgeFault("disconnected", "simulated arm is not connected; call connect() first")
        xyz = np.asarray(self.twin.tcp(q), dtype=float)
        if self.drift:
            p0 = self._p0
            fam = getattr(self.true_ps, "family", None)
            if fam is not None:
                xyz = xyz + fam.fk(q, p0 + self._drift_rates * t) - fam.fk(q, p0)
            else:
                model = self.true_ps.model()
                moved = model.with_parameters(dict(zip(self.drift_names, p0 + self._drift_rates * t)))
                xyz = xyz + moved.tcp(q) - model.tcp(q)
        return xyz

    def true_tcp(self) -> np.ndarray:
        """The true TCP now, from the true robot's PyBullet twin (and the drift)."""
        q = self.q_true
        return self._true_tcp_at(q, self._k * self.period)

    def measure_tcp_stamped(self) -> tuple[float, np.ndarray]:
        """A TCP measurement and its time stamp: the tick of the arm state it measured (the
        arm's state is constant between ticks). The true TCP plus isotropic Gaussian noise
        (``tcp_noise`` m), and now and then a glitch (``faults.tcp_glitch_rate``)."""
        self._count_call()
        q = self.q_true
        t = self._k * self.period
        xyz = self._true_tcp_at(q, t)
        if self.tcp_noise:
            xyz = xyz + self.rng.normal(0.0, self.tcp_noise, 3)
        rate, size = float(self.faults.tcp_glitch_rate), float(self.faults.tcp_glitch_size)
        if not (0.0 <= rate <= 1.0 and 0.0 <= size <= 10.0):
            raise BridgeFault("command", f"tcp_glitch_rate must be in [0, 1] and tcp_glitch_size in [0, 10] m; "
                                         f"got {rate} and {size}")
        if rate > 0 and self.rng.random() < rate:
            d = self.rng.normal(size=3)
            xyz = xyz + size * d / np.linalg.norm(d)
            self.n_tcp_glitches += 1
            self.tcp_glitch_times.append(t)
        return t, xyz

    def measure_tcp(self) -> np.ndarray:
        """A TCP measurement (:meth:`measure_tcp_stamped` without the stamp)."""
        return self.measure_tcp_stamped()[1]


#: s: the period of the scripted sweep (joint 1; joint j at j times its rate)
SWEEP_PERIOD_S = 8.0
#: fractions of a joint's swing the sweep tries, widest first
SWEEP_FRACTIONS = (1.0, 0.5, 0.25, 0.125, 0.0)


def sweep_motion(twin: "Twin", q_home: ArrayLike, *, period_s: float = SWEEP_PERIOD_S, samples: int = 400) -> Callable[[float], np.ndarray] | None:
    """A scripted motion ``t -> q`` about ``q_home`` that never collides in ``twin``'s scene:
    every joint swings sinusoidally (joint 1 once per period, joint j j times as fast) over up
    to a sixth of its range; the widest swing (joint 1 first) whose ``samples`` states along a
    whole period are collision-free and at least a centimetre clear of everything is chosen.
    Three joints or fewer try every combination of :data:`SWEEP_FRACTIONS`; more joints swing
    all but the first by one common fraction. None when no joint can swing at all (the arm then
    holds still)."""
    import itertools

    ps = twin.params
    home = np.clip(np.asarray(q_home, dtype=float), ps.lower, ps.upper)
    span = ps.upper - ps.lower
    full = np.minimum(span / 6.0, np.maximum(np.minimum(home - ps.lower, ps.upper - home), span / 12.0))
    n = len(home)
    rates = np.arange(1.0, n + 1.0)

    def states(a, n):
        t = np.linspace(0.0, period_s, n, endpoint=False)
        return np.clip(home + a * np.sin(2 * np.pi * t[:, None] / period_s * rates), ps.lower, ps.upper)

    def free(a, n):
        Q = states(a, n)
        return not twin.check_batch(Q)[0].any() and min(twin.clearance(q, 0.01) for q in Q[::8]) >= 0.01

    fractions = SWEEP_FRACTIONS
    if n <= 3:
        combos = sorted(itertools.product(fractions, repeat=n), key=lambda f: (-f[0], -sum(f[1:]), -f[min(1, n - 1)]))
    else:
        combos = sorted(((f0,) + (f,) * (n - 1) for f0 in fractions for f in fractions), key=lambda f: (-f[0], -f[1]))
    for f in combos:
        a = full * np.array(f)
        if not a.any():
            continue
        if free(a, samples // 4) and free(a, samples):
            return lambda tt, a=a: np.clip(home + a * np.sin(2 * np.pi * float(tt) / period_s * rates),
                                          ps.lower, ps.upper)
    return None
