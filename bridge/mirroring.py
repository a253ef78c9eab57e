"""Mirroring: read the arm's feedback at a fixed rate, set the twin, compute the twin's TCP and
collision state, and publish every :class:`~armtwin.bridge.stream.Sample` on a
:class:`~armtwin.bridge.stream.SampleBus` (logs, MCAP files, the live view and server, a status
line: :mod:`armtwin.bridge.stream`).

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

from typing import TYPE_CHECKING, Any, Callable

import time
from dataclasses import dataclass, field

import numpy as np

from .errors import BridgeFault
from .safety import check_sample_time
from .sinks import TableSink
from .stream import CollisionWatch, RunInfo, Sample, SampleBus, clock_epoch

if TYPE_CHECKING:
    from armtwin.twin import Twin

    from .correcting import TwinSwap

#: feedback older than this (s) is flagged ``stale`` (the safety layer's default limit)
STALE_AFTER_S = 0.25
#: mirroring gives up after this long without a fresh sample (s)
GIVE_UP_AFTER_S = 2.0
#: the rates mirroring runs at (Hz): a cycle reads the device, sets the twin and logs (at most
#: 10 kHz); the slowest takes one sample every 100 s
MIN_RATE_HZ, MAX_RATE_HZ = 0.01, 10_000.0


class Sampler:
    """Turns a joint state into a :class:`Sample`: sets the twin (clipped to its limits, flagged
    when the feedback lies outside), twin TCP, collision verdict and colliding pairs (and every
    link's pose when ``links``, by default when a subscriber of ``bus`` wants them), then
    publishes it on ``bus`` and calls ``on_sample``. ``epoch``: the Unix time at which the
    backend's clock read 0 (:func:`~armtwin.bridge.stream.clock_epoch`); None anchors the first
    sample's time to the wall clock."""

    def __init__(self, twin: "Twin | TwinSwap", *, bus: SampleBus | None = None, on_sample: Callable[..., Any] | None = None, check_collision: bool = True,
                 stale_after_s: float = STALE_AFTER_S, epoch: float | None = None, links: bool | None = None):
        self.twin = twin
        self.stale_after_s = float(stale_after_s)
        self.ps = twin.params
        self.joint_names = tuple(self.ps.joint_names)
        self.bus = bus
        self.on_sample = on_sample
        self.check_collision = check_collision
        self.epoch = epoch
        self.links = bool(bus.wants_links if links is None and bus is not None else links)
        self.twin_time = 0.0          # seconds spent updating the twin
        self.count = 0

    def __call__(self, state, *, age: float, q_cmd=None) -> Sample:
        t0 = time.perf_counter()
        q = np.asarray(state.q, dtype=float)
        flags = list(state.flags)
        if not state.valid or not age <= self.stale_after_s:
            flags.append("stale")
        links, contacts = None, ()
        if np.all(np.isfinite(q)):
            q_twin = np.clip(q, self.ps.lower, self.ps.upper)
            if np.any(q_twin != q):
                flags.append("outside-limits")
            self.twin.set_q(q_twin)
            if self.links:
                links = self.twin.link_poses()
                tcp = links["tcp"][0].copy()
            else:
                tcp = self.twin.tcp()
            collision = self.twin.in_collision() if self.check_collision else False
            if collision:
                contacts = tuple((a, b) for a, b in self.twin.contacts())
        else:
            tcp, collision = np.full(3, np.nan), False
            flags.append("non-finite")
        self.twin_time += time.perf_counter() - t0
        if self.epoch is None:
            self.epoch = time.time() - float(state.t) - max(float(age), 0.0)
        sample = Sample(t=self.epoch + float(state.t), seq=int(state.seq), joint_names=self.joint_names, q=q.copy(),
                        tcp=np.asarray(tcp, dtype=float), collision=bool(collision), valid=bool(state.valid),
                        age=float(age), flags=tuple(flags),
                        q_cmd=None if q_cmd is None else np.asarray(q_cmd, dtype=float).copy(), contacts=contacts,
                        links=links, dq=None if state.dq is None else np.asarray(state.dq, dtype=float).copy())
        self.count += 1
        if self.bus is not None:
            self.bus.publish(sample)
        if self.on_sample is not None:
            self.on_sample(sample)
        return sample


@dataclass
class MirrorStats:
    """What a mirror run did. ``cycle_s`` per-cycle work time (read + twin + log), wall seconds;
    ``dropped`` samples the sinks (logs, MCAP files) lost, ``drops`` every subscriber's by name;
    ``collisions`` samples the twin found in collision and ``collision_onsets`` the samples where
    a collision began."""

    samples: int = 0
    invalid: int = 0
    dropped: int = 0
    overruns: int = 0
    duration_s: float = 0.0
    twin_s: float = 0.0
    cycle_s: list = field(default_factory=list)
    last: Sample | None = None
    drops: dict = field(default_factory=dict)
    collisions: int = 0
    collision_onsets: list = field(default_factory=list)

    def summary(self) -> dict:
        c = np.asarray(self.cycle_s) if self.cycle_s else np.zeros(1)
        return {"samples": self.samples, "invalid": self.invalid, "dropped": self.dropped,
                "overruns": self.overruns, "duration_s": self.duration_s,
                "rate_hz": self.samples / self.duration_s if self.duration_s > 0 else 0.0,
                "cycle_p50_ms": float(np.percentile(c, 50) * 1e3), "cycle_p99_ms": float(np.percentile(c, 99) * 1e3),
                "twin_share": float(self.twin_s / max(float(np.sum(c)), 1e-12)), "drops": dict(self.drops),
                "collisions": self.collisions,
                "collision_onsets": [{"t": s.t, "seq": s.seq, "q": s.q.tolist(), "contacts": [list(p) for p in s.contacts]}
                                     for s in self.collision_onsets]}


def status_text(sample: Sample) -> str:
    """The one-line live status of a sample."""
    flags = ",".join(sample.flags) or "-"
    q = ",".join(f"{v:+.3f}" for v in sample.q)
    x, y, z = sample.tcp
    return (f"seq {sample.seq:>7}  q=({q})  tcp=({x:+.3f},{y:+.3f},{z:+.3f}) m  age {max(sample.age, 0.0) * 1e3:5.1f} ms  "
            f"{'COLLISION' if sample.collision else 'clear'}  {'ok' if sample.valid else 'NO FEEDBACK'}  {flags}")


def mirror(backend: Any, twin: "Twin | TwinSwap", *, rate_hz: float | None = 100.0, duration_s: float | None = None,
           log_path: Any = None, on_sample: Callable[..., Any] | None = None, log_format: str | None = None, max_samples: int | None = None,
           check_collision: bool = True, status: Callable[[str], Any] | None = None, status_every_s: float = 0.1,
           stale_after_s: float = STALE_AFTER_S, give_up_after_s: float | None = GIVE_UP_AFTER_S,
           log_truncate: bool = False, bus: SampleBus | None = None, command: str = "mirror",
           on_cycle=None) -> MirrorStats:
    """Mirror ``backend`` onto ``twin`` at ``rate_hz`` (None: as fast as possible) for
    ``duration_s`` of the backend's clock (None: until Ctrl-C, a fault, or the end of a replayed
    recording).

    Every sample goes to ``bus`` (its sinks and subscribers; opened here with the run's
    :class:`~armtwin.bridge.stream.RunInfo` and closed on the way out) and to a log at
    ``log_path`` (a shorthand for a CSV or JSON-lines sink). ``on_sample(sample)`` is called
    from the loop and must not block. ``status(text)`` gets a status line at most every
    ``status_every_s``, from its own thread. Samples older than ``stale_after_s`` are flagged
    ``stale``; ``give_up_after_s`` without a fresh one raises ``BridgeFault('timeout')`` (None:
    never). ``on_cycle(state, sample)`` is called at the end of every cycle, the joint state as
    read and its published sample (the cycle boundary where a self-correcting twin is swapped,
    :class:`~armtwin.bridge.correcting.TwinSwap`). A fault from the backend (disconnect, firmware
    reboot) or a sink (a full disk) ends the loop and is re-raised; on any exit (Ctrl-C and SIGTERM included) the arm is stopped
    first, then every sink is drained and closed.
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
    bus = bus if bus is not None else SampleBus()
    if log_path:
        bus.subscribe(TableSink(log_path, truncate=log_truncate, fmt=log_format))
    watch = CollisionWatch()
    bus.subscribe(watch)
    if status is not None:
        last = [-1e18]

        def show(s: Sample) -> None:
            if s.t - last[0] >= status_every_s:
                last[0] = s.t
                status(status_text(s))

        bus.subscribe(show, name="status", latest=True)
    epoch = clock_epoch(backend)
    clock, sleep = backend.clock, backend.sleep
    try:
        bus.open(RunInfo.from_twin(twin, command, start_unix=epoch + clock()))
    except BaseException:
        backend.stop()
        raise
    t_start = clock()              # after the sinks opened (an MCAP file, a server take a moment)
    sampler = Sampler(twin, bus=bus, on_sample=on_sample, check_collision=check_collision,
                      stale_after_s=stale_after_s, epoch=epoch)
    stats = MirrorStats()
    period = 1.0 / rate_hz if rate_hz else 0.0
    next_t = t_start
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
            if "stale" not in sample.flags and "non-finite" not in sample.flags:
                last_fresh = now
            elif give_up_after_s is not None and now - last_fresh > give_up_after_s:
                stats.samples += 1
                stats.invalid += 0 if state.valid else 1
                raise BridgeFault("timeout", f"no fresh feedback for {now - last_fresh:.2f} s (allowed "
                                             f"{give_up_after_s:g} s; samples older than {stale_after_s * 1000:.0f} ms "
                                             "are stale); mirroring stopped, the log is complete")
            if on_cycle is not None:
                on_cycle(state, sample)
            stats.cycle_s.append(time.perf_counter() - w0)
            stats.samples += 1
            stats.invalid += 0 if state.valid else 1
            stats.last = sample
            if max_samples is not None and stats.samples >= max_samples:
                break
            if duration_s is not None and clock() - t_start >= duration_s - 1e-9:
                break
            if getattr(backend, "finished", False):      # a replayed recording has no more samples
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
        try:
            bus.close()
        finally:
            stats.drops = bus.drops()
            stats.dropped = sum(int(getattr(s, "dropped", 0)) for s in bus.subscribers if hasattr(s, "path"))
            stats.collisions, stats.collision_onsets = watch.samples, list(watch.onsets)
    return stats
