"""Samples as a stream: one sample type, one observation type, a bus that fans them out to any
number of subscribers without blocking the loop that produces them.

A :class:`Sample` is what the mirror loop (and every cycle of a motion through the safety
layer) knows about one joint measurement: its time, the feedback sequence number, the robot's
joint names, the measured and commanded joints, the twin's TCP and collision verdict (and the
colliding pairs), the fault and staleness flags, and - when a subscriber asks for them - the
world pose of every link (what a ``/tf`` of the arm publishes). An :class:`Observation` is one
TCP measurement at a joint state: what measuring produces and identification consumes
(:func:`armtwin.identify.recording.observations_measurements`), in memory.

**Time.** ``t`` is Unix time (s): when the joints were measured, on the backend's clock
anchored to the wall clock once at the start of the run (:func:`clock_epoch`: a simulated arm on
a virtual clock runs ahead of the wall clock; a replayed recording keeps its own stamps).
Every file armtwin writes uses this one time base; its absolute start is the first sample's
``t`` (and the ``start_unix`` of :class:`RunInfo`, in an MCAP file's metadata).

**The bus.** :meth:`SampleBus.publish` hands an item to every subscriber and returns at once: a
sink (a log, an MCAP file, a live server) has its own bounded queue and writer thread
(:class:`armtwin.bridge.log.QueuedWorker`); a callback runs on its own thread behind its own
bounded queue (:class:`CallbackSubscriber`) unless it is registered ``inline`` (it must then be
as cheap as appending to a list: the collision watch, the live view's latest-value setters). A
subscriber that falls behind drops its own items and counts them (``dropped``); the loop and the
other subscribers never wait for it.
"""
from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

#: how often a callback subscriber's thread looks for queued items (s)
POLL_S = 0.005


@dataclass(frozen=True)
class Sample:
    """One joint measurement mirrored onto the twin (SI units, model joint order).

    ``t`` Unix time (s) the joints were measured; ``seq`` the feedback sequence number; ``q`` the
    measured joints (named by ``joint_names``); ``q_cmd`` the command sent in that cycle (None
    while only mirroring); ``tcp`` the twin's TCP at ``q`` (base frame, m; NaN for non-finite
    joints); ``collision`` the twin's verdict and ``contacts`` its colliding pairs; ``valid``
    False when no fresh feedback arrived; ``age`` the feedback age (s); ``flags`` device and
    staleness flags (``stale``, ``outside-limits``, ``non-finite``, ``mstop``, ...); ``links``
    the world pose of every link (name -> (xyz, quaternion xyzw)) when asked for; ``dq`` the
    joint velocities where the device reports them.
    """

    t: float
    seq: int
    joint_names: tuple[str, ...]
    q: np.ndarray
    tcp: np.ndarray
    collision: bool
    valid: bool = True
    age: float = 0.0
    flags: tuple[str, ...] = ()
    q_cmd: np.ndarray | None = None
    contacts: tuple[tuple[str, str], ...] = ()
    links: dict[str, tuple[np.ndarray, np.ndarray]] | None = field(default=None, repr=False)
    dq: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.joint_names)

    def row(self) -> dict[str, Any]:
        """The sample as one flat record of a CSV or JSON-lines log: each joint by its name, the
        TCP ``x, y, z``, ``t, seq, valid, age, collision, flags``, each command as
        ``<name>_cmd`` (empty without one) and ``contacts`` as ``a-b`` pairs."""
        out: dict[str, Any] = {name: float(v) for name, v in zip(self.joint_names, self.q)}
        out.update(x=float(self.tcp[0]), y=float(self.tcp[1]), z=float(self.tcp[2]), t=float(self.t),
                   seq=int(self.seq), valid=bool(self.valid), age=float(self.age), collision=bool(self.collision),
                   flags=list(self.flags))
        for i, name in enumerate(self.joint_names):
            out[f"{name}_cmd"] = None if self.q_cmd is None else float(self.q_cmd[i])
        out["contacts"] = [f"{a}-{b}" for a, b in self.contacts]
        return out


@dataclass(frozen=True)
class Observation:
    """One TCP measurement at a joint state: ``t`` Unix time (s), ``q`` the joints (named by
    ``joint_names``), ``tcp`` the measured TCP (base frame, m), ``sigma`` its per-axis standard
    error (m) or None, ``index`` the pose's number in its campaign (0-based)."""

    t: float
    joint_names: tuple[str, ...]
    q: np.ndarray
    tcp: np.ndarray
    sigma: np.ndarray | None = None
    index: int = 0


@dataclass(frozen=True)
class Estimate:
    """The online estimator's state at one moment (``mirror --correct``): ``t`` Unix time (s);
    ``names`` the calibration parameters; ``p`` the estimate and ``std`` its standard errors (m,
    NaN before the information is full rank); ``twin_p`` the values the twin in use carries and
    ``twin_version`` its number (0: the user's); ``condition_number`` of the information;
    ``n_accepted``/``n_rejected`` observations; ``moved_sigmas``/``tcp_effect_m`` how far the
    estimate is from the twin (Mahalanobis sigmas, largest TCP change); ``note`` what happened
    (a swap, a suggested pose), else empty."""

    t: float
    names: tuple[str, ...]
    p: np.ndarray
    std: np.ndarray
    twin_p: np.ndarray
    twin_version: int = 0
    condition_number: float = float("inf")
    n_accepted: int = 0
    n_rejected: int = 0
    moved_sigmas: float = float("nan")
    tcp_effect_m: float = float("nan")
    note: str = ""


@dataclass(frozen=True)
class RunInfo:
    """What every sink needs to know before the first sample: the robot (name, joint names and
    types, the link tree ``link -> parent``, its URDF), the scene, the command, the Unix time of
    the start, and whether samples carry link poses."""

    robot: str
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    parents: dict[str, str]
    root: str
    urdf: str
    scene: Any = None
    command: str = ""
    start_unix: float = 0.0
    #: the run carries :class:`Estimate` items (a self-correcting twin): outputs add their channel
    estimates: bool = False

    @classmethod
    def from_twin(cls, twin, command: str = "", start_unix: float | None = None) -> "RunInfo":
        """The run information of a :class:`~armtwin.twin.Twin` (its parameter set, URDF, scene);
        a twin that corrects itself (:class:`~armtwin.bridge.correcting.TwinSwap`) adds estimates."""
        ps = twin.params
        parents = dict(twin.parent_of)
        root = next(n for n, i in twin.link_index.items() if i == -1)
        return cls(robot=ps.name, joint_names=tuple(ps.joint_names), joint_types=tuple(ps.joint_types),
                   parents=parents, root=root, urdf=twin.urdf_text, scene=twin.scene, command=command,
                   start_unix=time.time() if start_unix is None else float(start_unix),
                   estimates=bool(getattr(twin, "corrects", False)))


@runtime_checkable
class Sink(Protocol):
    """A subscriber that records or serves the stream: ``open`` once before the first item,
    ``put`` (never blocks; False when the item was dropped and counted in ``dropped``), ``close``
    (drains what was queued, then releases the file or server; idempotent). ``wants_links``:
    samples must carry link poses."""

    name: str
    dropped: int
    wants_links: bool

    def open(self, info: RunInfo) -> None: ...
    def put(self, item: Sample | Observation) -> bool: ...
    def close(self) -> None: ...


def clock_epoch(backend) -> float:
    """The Unix time at which ``backend.clock()`` read 0: the backend's own ``epoch`` (a replayed
    recording) or the wall clock now minus its clock now."""
    epoch = getattr(backend, "epoch", None)
    if epoch is not None:
        return float(epoch)
    return time.time() - float(backend.clock())


class CallbackSubscriber:
    """A callback on its own thread behind a bounded queue (``maxsize``): ``put`` never waits; an
    item that finds the queue full is dropped and counted. ``latest`` keeps only the newest item
    (a status line or a view wants the present, not the backlog): an older one it replaces is
    counted in ``superseded``, not as a drop. An exception in the callback stops this subscriber
    only (kept in ``error``)."""

    wants_links = False

    def __init__(self, fn: Callable[[Any], None], name: str = "callback", *, maxsize: int = 256,
                 latest: bool = False, wants_links: bool = False):
        self.fn = fn
        self.name = name
        self.maxsize = 1 if latest else int(maxsize)
        self.latest = latest
        self.wants_links = wants_links
        self.dropped = 0
        self.superseded = 0
        self.delivered = 0
        self.error: BaseException | None = None
        self._pending: collections.deque = collections.deque()
        self._closing = False
        self._thread: threading.Thread | None = None

    def open(self, info: RunInfo) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"subscriber-{self.name}", daemon=True)
            self._thread.start()

    def put(self, item) -> bool:
        if self.error is not None or self._closing:
            self.dropped += 1
            return False
        if len(self._pending) >= self.maxsize:
            if not self.latest:
                self.dropped += 1
                return False
            try:
                self._pending.popleft()
                self.superseded += 1
            except IndexError:
                pass
        self._pending.append(item)
        return True

    def _run(self) -> None:
        while True:
            closing = self._closing
            try:
                item = self._pending.popleft()
            except IndexError:
                if closing:
                    return
                time.sleep(POLL_S)
                continue
            try:
                self.fn(item)
                self.delivered += 1
            except BaseException as exc:        # the loop goes on without this subscriber
                self.error = exc
                self.dropped += len(self._pending) + 1
                self._pending.clear()
                return

    def close(self) -> None:
        self._closing = True
        if self._thread is not None:
            self._thread.join()


class InlineSubscriber:
    """A callback called in the producing loop (it must not block: append to a list, set a
    latest value)."""

    wants_links = False

    def __init__(self, fn: Callable[[Any], None], name: str = "inline"):
        self.fn = fn
        self.name = name
        self.dropped = 0

    def open(self, info: RunInfo) -> None:
        pass

    def put(self, item) -> bool:
        self.fn(item)
        return True

    def close(self) -> None:
        pass


class SampleBus:
    """Fans samples and observations out to subscribers (:class:`Sink` objects, or callbacks
    wrapped by :meth:`subscribe`). :meth:`open` opens every subscriber with the run's
    :class:`RunInfo`; :meth:`publish` never blocks; :meth:`close` closes them all (each drains
    its queue) even when one fails, and re-raises the first failure."""

    def __init__(self, subscribers=()):
        self.subscribers: list = list(subscribers)
        self.published = 0
        self.info: RunInfo | None = None
        self.closed = False

    def subscribe(self, fn_or_sink, *, name: str | None = None, inline: bool = False, maxsize: int = 256,
                  latest: bool = False):
        """Add a subscriber: a :class:`Sink`, or a callback run on its own thread (``inline``: in the
        loop). Returns it (its ``dropped`` counts what it lost)."""
        if isinstance(fn_or_sink, Sink):
            sub = fn_or_sink
        elif inline:
            sub = InlineSubscriber(fn_or_sink, name or getattr(fn_or_sink, "__name__", "inline"))
        else:
            sub = CallbackSubscriber(fn_or_sink, name or getattr(fn_or_sink, "__name__", "callback"),
                                     maxsize=maxsize, latest=latest)
        self.subscribers.append(sub)
        if self.info is not None:
            sub.open(self.info)
        return sub

    @property
    def wants_links(self) -> bool:
        """Whether any subscriber needs the link poses of every sample."""
        return any(getattr(s, "wants_links", False) for s in self.subscribers)

    def open(self, info: RunInfo) -> "SampleBus":
        """Open every subscriber (a failure closes the ones already open and propagates)."""
        self.info = info
        opened = []
        try:
            for sub in self.subscribers:
                sub.open(info)
                opened.append(sub)
        except BaseException:
            for sub in opened:
                try:
                    sub.close()
                except Exception:
                    pass
            raise
        return self

    def publish(self, item: Sample | Observation) -> None:
        """Hand ``item`` to every subscriber (a sink whose writer failed raises its error here,
        so the loop stops the arm)."""
        self.published += 1
        for sub in self.subscribers:
            sub.put(item)

    def drops(self) -> dict[str, int]:
        """Items each subscriber dropped, by name."""
        return {s.name: int(s.dropped) for s in self.subscribers}

    def close(self) -> None:
        """Close every subscriber (idempotent); the first failure is raised after all closed."""
        if self.closed:
            return
        self.closed = True
        first: BaseException | None = None
        for sub in self.subscribers:
            try:
                sub.close()
            except BaseException as exc:
                first = first or exc
        if first is not None:
            raise first

    def __enter__(self) -> "SampleBus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class CollisionWatch:
    """An inline subscriber that keeps the onsets of the twin's collision verdicts: every
    sample where a collision starts (``t``, ``seq``, the joints, the colliding pairs) and the
    number of samples in collision."""

    wants_links = False

    def __init__(self, name: str = "collisions"):
        self.name = name
        self.dropped = 0
        self.samples = 0
        self.onsets: list[Sample] = []
        self._in = False

    def open(self, info: RunInfo) -> None:
        pass

    def put(self, item) -> bool:
        if isinstance(item, Sample):
            if item.collision:
                self.samples += 1
                if not self._in:
                    self.onsets.append(item)
            self._in = bool(item.collision)
        return True

    def close(self) -> None:
        pass


def utc_text(t_unix: float) -> str:
    """``t_unix`` as an ISO 8601 UTC time with milliseconds (``2026-05-01T12:00:00.123Z``)."""
    import datetime

    try:
        d = datetime.datetime.fromtimestamp(float(t_unix), tz=datetime.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return f"{t_unix:.3f} s"
    return d.strftime("%Y-%m-%dT%H:%M:%S.") + f"{d.microsecond // 1000:03d}Z"
