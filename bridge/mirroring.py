"""Mirroring: read the arm's feedback at a fixed rate, set the twin, compute the twin's TCP and
collision state, log every sample and hand it to subscribers (a live view, a status line).

A sample whose feedback is missing, older than ``stale_after_s`` or frozen (its measurement
time no longer advances) carries the flag ``stale``; non-finite joints carry ``non-finite``.
When no fresh sample arrives for ``give_up_after_s`` (a silent or garbled board, a hung
driver) mirroring ends with a ``BridgeFault`` after stopping the arm and closing the log. Ages
are measured on the host's clock: a valid sample that claims to be measured in the future, at a
time that is not finite or before the sample it follows is logged with the flag ``clock`` and
ends mirroring with ``BridgeFault('clock')`` (:func:`~armtwin.bridge.safety.check_sample_time`).
The loop runs at :data:`MIN_RATE_HZ` .. :data:`MAX_RATE_HZ`; a period longer than what is left of ``duration_s``
is cut short, so the run ends on time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .errors import BridgeFault
from .log import SampleLog
from .safety import check_sample_time

#: feedback older than this (s) is flagged ``stale`` (the safety layer's default limit)
STALE_AFTER_S = 0.25
#: mirroring gives up after this long without a fresh sample (s)
GIVE_UP_AFTER_S = 2.0
#: the rates mirroring runs at (Hz): a cycle reads the device, sets the twin and logs (at most
#: 10 kHz); the slowest takes one sample every 100 s
MIN_RATE_HZ, MAX_RATE_HZ = 0.01, 10_000.0


class Sampler:
    """Turns a joint state into a sample: sets the twin (clipped to its limits, flagged when
    the feedback lies outside), twin TCP and collision, then logs it and calls ``on_sample``."""

    def __init__(self, twin, *, log: SampleLog | None = None, on_sample=None, check_collision: bool = True,
                 stale_after_s: float = STALE_AFTER_S):
        self.twin = twin
        self.stale_after_s = float(stale_after_s)
        self.ps = twin.params
        self.log = log
        self.on_sample = on_sample
        self.check_collision = check_collision
        self.twin_time = 0.0          # seconds spent updating the twin
        self.count = 0

    def __call__(self, state, *, age: float, q_cmd=None) -> dict:
        t0 = time.perf_counter()
        q = np.asarray(state.q, dtype=float)
        flags = list(state.flags)
        if not state.valid or not age <= self.stale_after_s:
            flags.append("stale")
        if np.all(np.isfinite(q)):
            q_twin = np.clip(q, self.ps.lower, self.ps.upper)
            if np.any(q_twin != q):
                flags.append("outside-limits")
            self.twin.set_q(q_twin)
            tcp = self.twin.tcp()
            collision = self.twin.in_collision() if self.check_collision else False
        else:
            tcp, collision = np.full(3, np.nan), False
            flags.append("non-finite")
        self.twin_time += time.perf_counter() - t0
        sample = {"t": float(state.t), "seq": int(state.seq), "valid": bool(state.valid), "age": float(age),
                  "q1": float(q[0]), "q2": float(q[1]), "q3": float(q[2]),
                  "x": float(tcp[0]), "y": float(tcp[1]), "z": float(tcp[2]),
                  "collision": bool(collision), "flags": flags}
        if q_cmd is not None:
            sample["q_cmd"] = [float(v) for v in q_cmd]
        self.count += 1
        if self.log is not None:
            self.log.put(sample)
        if self.on_sample is not None:
            self.on_sample(sample)
        return sample


@dataclass
class MirrorStats:
    """What a mirror run did. ``cycle_s`` per-cycle work time (read + twin + log), wall seconds."""

    samples: int = 0
    invalid: int = 0
    dropped: int = 0
    overruns: int = 0
    duration_s: float = 0.0
    twin_s: float = 0.0
    cycle_s: list = field(default_factory=list)
    last: dict | None = None

    def summary(self) -> dict:
        c = np.asarray(self.cycle_s) if self.cycle_s else np.zeros(1)
        return {"samples": self.samples, "invalid": self.invalid, "dropped": self.dropped,
                "overruns": self.overruns, "duration_s": self.duration_s,
                "rate_hz": self.samples / self.duration_s if self.duration_s > 0 else 0.0,
                "cycle_p50_ms": float(np.percentile(c, 50) * 1e3), "cycle_p99_ms": float(np.percentile(c, 99) * 1e3),
                "twin_share": float(self.twin_s / max(float(np.sum(c)), 1e-12))}


def status_text(sample: dict) -> str:
    """The one-line live status of a sample."""
    flags = ",".join(sample["flags"]) or "-"
    return (f"seq {sample['seq']:>7}  q=({sample['q1']:+.3f},{sample['q2']:+.3f},{sample['q3']:+.3f})  "
            f"tcp=({sample['x']:+.3f},{sample['y']:+.3f},{sample['z']:+.3f}) m  age {max(sample['age'], 0.0) * 1e3:5.1f} ms  "
            f"{'COLLISION' if sample['collision'] else 'clear'}  {'ok' if sample['valid'] else 'NO FEEDBACK'}  {flags}")


def mirror(backend, twin, *, rate_hz: float | None = 100.0, duration_s: float | None = None,
           log_path=None, on_sample=None, log_format: str | None = None, max_samples: int | None = None,
           check_collision: bool = True, status=None, status_every_s: float = 0.1,
           stale_after_s: float = STALE_AFTER_S, give_up_after_s: float | None = GIVE_UP_AFTER_S,
           log_truncate: bool = False) -> MirrorStats:
    """Mirror ``backend`` onto ``twin`` at ``rate_hz`` (None: as fast as possible) for
    ``duration_s`` of the backend's clock (None: until Ctrl-C or a fault).

    ``on_sample(sample)`` is called from the loop and must not block. ``status(text)`` gets
    a status line at most every ``status_every_s``. Samples older than ``stale_after_s`` are
    flagged ``stale``; ``give_up_after_s`` without a fresh one raises ``BridgeFault('timeout')``
    (None: never). A fault from the backend (disconnect, firmware reboot) or the log (a full
    disk) ends the loop and is re-raised; on any exit (Ctrl-C and SIGTERM included) the arm is
    stopped first, then the log is drained and closed.
    """
    if rate_hz is not None and not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
        raise BridgeFault("command", f"rate_hz must be {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz; got {rate_hz}")
    if duration_s is not None and not 0 < duration_s < float("inf"):
        raise BridgeFault("command", f"duration_s must be a finite number of seconds > 0; got {duration_s}")
    if not stale_after_s > 0 or (give_up_after_s is not None and not give_up_after_s > 0):
        raise BridgeFault("command", f"stale_after_s and give_up_after_s must be > 0; got {stale_after_s}, "
                                     f"{give_up_after_s}")
    if not getattr(backend, "connected", True):
        backend.connect()
    log = SampleLog(log_path, log_format, truncate=log_truncate) if log_path else None
    sampler = Sampler(twin, log=log, on_sample=on_sample, check_collision=check_collision,
                      stale_after_s=stale_after_s)
    stats = MirrorStats()
    period = 1.0 / rate_hz if rate_hz else 0.0
    clock, sleep = backend.clock, backend.sleep
    t_start = clock()
    next_t = t_start
    last_status = -1e9
    last_fresh = t_start
    previous_t = None
    t_end = None if duration_s is None else t_start + duration_s
    try:
        while True:
            w0 = time.perf_counter()
            state = backend.read()
            now = clock()
            clock_fault = None
            if state.valid:
                try:
                    check_sample_time(state, now, previous_t)
                    previous_t = float(state.t)
                except BridgeFault as exc:
                    clock_fault = exc
                    state = type(state)(state.t, state.q, state.dq, state.seq, state.valid, (*state.flags, "clock"))
            sample = sampler(state, age=state.age(now))
            if clock_fault is not None:
                stats.samples += 1
                raise clock_fault
            if "stale" not in sample["flags"] and "non-finite" not in sample["flags"]:
                last_fresh = now
            elif give_up_after_s is not None and now - last_fresh > give_up_after_s:
                stats.samples += 1
                stats.invalid += 0 if state.valid else 1
                raise BridgeFault("timeout", f"no fresh feedback for {now - last_fresh:.2f} s (allowed "
                                             f"{give_up_after_s:g} s; samples older than {stale_after_s * 1000:.0f} ms "
                                             "are stale); mirroring stopped, the log is complete")
            stats.cycle_s.append(time.perf_counter() - w0)
            stats.samples += 1
            stats.invalid += 0 if state.valid else 1
            stats.last = sample
            if status is not None and now - last_status >= status_every_s:
                status(status_text(sample))
                last_status = now
            if max_samples is not None and stats.samples >= max_samples:
                break
            if duration_s is not None and clock() - t_start >= duration_s - 1e-9:
                break
            if period:
                next_t += period
                if t_end is not None:
                    next_t = min(next_t, t_end)      # a period longer than what is left ends on time
                remaining = next_t - clock()
                if remaining > 0:
                    sleep(remaining)
                else:
                    stats.overruns += 1
                    if remaining < -period:       # far behind: resynchronise, do not burst
                        next_t = clock()
    finally:
        try:
            backend.stop()
        except Exception:
            pass
        stats.duration_s = clock() - t_start
        stats.twin_s = sampler.twin_time
        if log is not None:
            log.close()
            stats.dropped = log.dropped
    return stats
