"""A twin that is replaced while the arm works, and the TCP measurements of a control loop.

:class:`TwinSwap` is the twin a control loop holds (the mirror loop's sampler, the safety layer
of :class:`~armtwin.bridge.SafeArm`): it forwards everything to the twin in use and counts the
collision verdicts it gives, per twin version. A new twin is built elsewhere (off the control
thread) and :meth:`TwinSwap.offer`-ed from any thread; only :meth:`TwinSwap.commit`, called by the
control loop at a cycle boundary (after a sample was published, before the next command), puts it
in use: one reference assignment, so every verdict of a cycle comes from one twin, and the loop
never runs without a loaded one (the old twin stays in use until the new one is loaded, and
stays open until :meth:`TwinSwap.release`). A new twin that puts the arm in collision where it
stands, while the twin in use does not, is not swapped in (the arm is there): the offer waits
until the arm has moved to a state the new twin finds free, or a newer twin replaces it. A held
object (``set_held``) moves over to the new twin.

:class:`TcpFeed` pairs a TCP source's samples (:mod:`armtwin.bridge.tcp_source`) with the loop's
joint samples (:class:`~armtwin.bridge.matching.TcpMatcher`): one :meth:`TcpFeed.step` per cycle,
on the control thread (the simulated tracker reads the simulated arm).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from .matching import MatchedTcp, TcpMatcher

__all__ = ["SwapEvent", "TcpFeed", "TwinSwap"]


@dataclass(frozen=True)
class SwapEvent:
    """One swap: the twin ``version`` now in use, since the arm-clock time ``t`` (s), after
    ``verdicts_before`` collision verdicts of the earlier twins; ``label`` says what it is (the
    parameter set's file); ``deferred`` cycles it waited for the arm to stand where it is free."""

    version: int
    t: float
    verdicts_before: int
    label: str = ""
    deferred: int = 0


class TwinSwap:
    """The twin a control loop uses, swapped only at a cycle boundary (module docstring).

    ``twin``: the twin in use at first (version 0). ``close_retired``: close a replaced twin at once
    (nothing else holds it: mirroring); else it stays open until :meth:`release` or :meth:`close`
    (a planner may still hold it).
    """

    #: a run with this twin carries estimates (``RunInfo.from_twin``)
    corrects = True

    def __init__(self, twin, *, close_retired: bool = False):
        self._current = twin
        self.version = 0
        self.close_retired = bool(close_retired)
        self.verdicts: dict[int, int] = {0: 0}
        self.swaps: list[SwapEvent] = []
        #: cycles an offer waited because the new twin put the arm in collision where it stood
        self.deferred = 0
        self.last_refusal: str | None = None
        self.retired: list[tuple[int, Any]] = []
        self._pending: tuple[Any, int, str] | None = None
        self._waited = 0
        self._lock = threading.Lock()
        self._held: float | None = getattr(twin, "held_radius", None)

    def __getattr__(self, name: str) -> Any:
        current = self.__dict__.get("_current")
        if current is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(current, name)

    # --- what the control loop calls -------------------------------------------------------------
    @property
    def current(self):
        """The twin in use now."""
        return self._current

    def in_collision(self, q=None) -> bool:
        """The twin in use's verdict (counted in ``verdicts`` under its version)."""
        self.verdicts[self.version] = self.verdicts.get(self.version, 0) + 1
        return bool(self._current.in_collision(q))

    def set_held(self, radius: float | None) -> None:
        """Hold (or let go of, None) an object: on the twin in use, and on every twin swapped in."""
        self._held = radius
        self._current.set_held(radius)

    @property
    def n_verdicts(self) -> int:
        return int(sum(self.verdicts.values()))

    @property
    def pending(self) -> int | None:
        """The version offered and not yet in use, or None."""
        p = self._pending
        return None if p is None else p[1]

    def offer(self, twin, version: int, label: str = "") -> None:
        """Offer a loaded twin (from any thread); a pending older offer is closed."""
        with self._lock:
            old, self._pending, self._waited = self._pending, (twin, int(version), str(label)), 0
        if old is not None:
            old[0].close()

    def commit(self, q=None, t: float = math.nan) -> SwapEvent | None:
        """At a cycle boundary (the control thread): put the offered twin in use, unless it finds
        the arm's joints ``q`` (where it stands) in collision while the twin in use does not.
        Returns the swap, or None."""
        with self._lock:
            pending = self._pending
            if pending is None:
                return None
            self._pending = None
        new, version, label = pending
        if self._held != getattr(new, "held_radius", None):
            new.set_held(self._held)
        if q is not None:
            qa = np.asarray(q, dtype=float)
            if np.all(np.isfinite(qa)):
                ps = self._current.params
                qc = np.clip(qa, ps.lower, ps.upper)
                if new.in_collision(qc) and not self._current.in_collision(qc):
                    self.deferred += 1
                    self._waited += 1
                    self.last_refusal = (f"twin {version} ({label}) puts the arm in contact where it stands "
                                         f"({', '.join('-'.join(p) for p in new.contacts(qc))}); kept twin "
                                         f"{self.version} until the arm stands where the new one is free")
                    with self._lock:
                        if self._pending is None:            # no newer offer came meanwhile
                            self._pending = pending
                            return None
                    new.close()
                    return None
        old, old_version = self._current, self.version
        self._current, self.version = new, version
        self.verdicts.setdefault(version, 0)
        event = SwapEvent(version, float(t), self.n_verdicts, label, self._waited)
        self._waited = 0
        self.swaps.append(event)
        if self.close_retired:
            old.close()
        else:
            self.retired.append((old_version, old))
        return event

    def release(self, below: int | None = None) -> None:
        """Close the replaced twins (those of versions below ``below``; None: all)."""
        keep = []
        for v, twin in self.retired:
            if below is None or v < below:
                twin.close()
            else:
                keep.append((v, twin))
        self.retired = keep

    def close(self) -> None:
        """Close every twin this holds: in use, replaced and pending (idempotent)."""
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            pending[0].close()
        self.release()
        self._current.close()

    def __enter__(self) -> "TwinSwap":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TcpFeed:
    """A TCP source's samples matched to a control loop's joint samples (module docstring).
    ``source``: a :class:`~armtwin.bridge.tcp_source.TcpSource`; ``matcher``: a
    :class:`~armtwin.bridge.matching.TcpMatcher` (default: 20 ms tolerance)."""

    def __init__(self, source, matcher: TcpMatcher | None = None):
        self.source = source
        self.matcher = matcher if matcher is not None else TcpMatcher()

    def step(self, state) -> list[MatchedTcp]:
        """One cycle: the joint sample ``state`` (``t`` on the arm's clock, ``q``, ``valid``) and
        every TCP sample that arrived; returns the matched ones."""
        out = self.matcher.add_joints(state.t, state.q, state.valid)
        for s in self.source.poll(0.0):
            out.extend(self.matcher.add_tcp(s))
        return out

    def flush(self) -> list[MatchedTcp]:
        return self.matcher.flush()

    def summary(self) -> dict:
        """What the source and the matcher counted: lines, accepted, rejected by reason (and the
        last rejection), matched, unmatched by reason."""
        st, ms = self.source.stats, self.matcher.stats
        return {"lines": st.lines, "accepted": st.accepted, "rejected": dict(st.rejected),
                "last_rejection": st.last_rejection, "matched": ms.matched, "unmatched": dict(ms.unmatched)}

    def close(self) -> None:
        self.source.close()
