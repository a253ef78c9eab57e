"""TCP samples matched to joint samples by time stamp (both on the arm's clock).

Joint samples ``(t, q)`` are buffered for ``buffer_s`` seconds. A TCP sample stamped ``ts`` is
resolved as soon as a joint sample at or after ``ts`` has arrived (or at :meth:`TcpMatcher.flush`):

- **interpolated** (``interpolate=True``, the default): linearly between the joint samples just
  before and just after ``ts`` when both are within ``tolerance_s`` of it (a sample exactly at
  ``ts`` is taken as it is);
- otherwise the **nearest** joint sample within ``tolerance_s``;
- otherwise it is **unmatched**, counted by reason in ``stats.unmatched``: ``"gap"`` (no joint
  sample within the tolerance), ``"old"`` (older than the joint buffer), ``"overflow"`` (more
  than ``max_pending`` TCP samples waiting for joints).

Joint samples that go backwards in time, repeat a stamp or are not finite are ignored (counted in
``stats.joints_ignored``). The result is plain arrays, what :meth:`OnlineEstimator.add` takes.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armtwin.errors import ArmtwinError

from .tcp_source import TcpSample

__all__ = ["MatchStats", "MatchedTcp", "TcpMatcher", "UNMATCHED"]

#: why a TCP sample found no joints
UNMATCHED = {"gap": "no joint sample within the tolerance", "old": "older than the joint buffer",
             "overflow": "too many TCP samples waiting for joint samples"}


@dataclass(frozen=True)
class MatchedTcp:
    """A TCP sample with the joints at its time stamp: ``how`` is ``"interpolated"`` or
    ``"nearest"``, ``dt`` the distance (s) to the farther joint sample used."""

    t: float
    q: np.ndarray
    tcp: np.ndarray
    sigma: np.ndarray | None
    how: str
    dt: float


@dataclass
class MatchStats:
    interpolated: int = 0
    nearest: int = 0
    unmatched: dict[str, int] = field(default_factory=dict)
    joints_ignored: int = 0

    @property
    def matched(self) -> int:
        return self.interpolated + self.nearest

    @property
    def n_unmatched(self) -> int:
        return sum(self.unmatched.values())


class TcpMatcher:
    """Match TCP samples to buffered joint samples (module docstring)."""

    def __init__(self, tolerance_s: float = 0.02, *, interpolate: bool = True, buffer_s: float = 2.0,
                 max_pending: int = 256):
        if not (math.isfinite(tolerance_s) and tolerance_s >= 0):
            raise ArmtwinError(f"the time-stamp tolerance must be >= 0 s; got {tolerance_s}")
        if not (math.isfinite(buffer_s) and buffer_s > tolerance_s):
            raise ArmtwinError(f"the joint buffer must be longer than the tolerance ({tolerance_s} s); got {buffer_s}")
        if int(max_pending) < 1:
            raise ArmtwinError(f"max_pending must be >= 1; got {max_pending}")
        self.tolerance_s = float(tolerance_s)
        self.interpolate = bool(interpolate)
        self.buffer_s = float(buffer_s)
        self.max_pending = int(max_pending)
        self.stats = MatchStats()
        self._jt: list[float] = []
        self._jq: list[np.ndarray] = []
        self._dropped_before: float = -math.inf     # joint samples before this were dropped
        self._pending: list[TcpSample] = []

    def _unmatched(self, reason: str) -> None:
        self.stats.unmatched[reason] = self.stats.unmatched.get(reason, 0) + 1

    def add_joints(self, t: float, q: Any, valid: bool = True) -> list[MatchedTcp]:
        """Buffer one joint sample (``valid=False``: ignored, as a stale feedback sample); returns
        the TCP samples this resolves."""
        tt = float(t)
        qa = np.asarray(q, dtype=float).reshape(-1)
        if not valid or not math.isfinite(tt) or not np.all(np.isfinite(qa)) or (self._jt and tt <= self._jt[-1]):
            self.stats.joints_ignored += 1
            return []
        self._jt.append(tt)
        self._jq.append(qa.copy())
        cut = bisect.bisect_left(self._jt, tt - self.buffer_s)
        if cut > 0:
            self._dropped_before = self._jt[cut - 1]
            del self._jt[:cut]
            del self._jq[:cut]
        out = []
        while self._pending and self._pending[0].t <= tt:
            m = self._resolve(self._pending.pop(0))
            if m is not None:
                out.append(m)
        return out

    def add_tcp(self, sample: TcpSample) -> list[MatchedTcp]:
        """One TCP sample: matched now when joints at or after its stamp are in, else held."""
        if self._jt and self._jt[-1] >= sample.t:
            m = self._resolve(sample)
            return [] if m is None else [m]
        bisect.insort(self._pending, sample, key=lambda s: s.t)
        if len(self._pending) > self.max_pending:
            self._pending.pop(0)
            self._unmatched("overflow")
        return []

    def flush(self) -> list[MatchedTcp]:
        """Resolve every held TCP sample with the joints there are (at the end of a run)."""
        out = [m for m in (self._resolve(s) for s in self._pending) if m is not None]
        self._pending.clear()
        return out

    def _resolve(self, s: TcpSample) -> MatchedTcp | None:
        ts, tol = float(s.t), self.tolerance_s
        if ts < self._dropped_before or not self._jt:
            self._unmatched("old" if self._jt else "gap")
            return None
        i = bisect.bisect_left(self._jt, ts)              # first joint sample at or after ts
        after = i if i < len(self._jt) else None
        before = i - 1 if i > 0 else None
        if after is not None and self._jt[after] == ts:
            self.stats.nearest += 1
            return MatchedTcp(ts, self._jq[after].copy(), s.xyz, s.sigma, "nearest", 0.0)
        if (self.interpolate and before is not None and after is not None
                and ts - self._jt[before] <= tol and self._jt[after] - ts <= tol):
            t0, t1 = self._jt[before], self._jt[after]
            w = (ts - t0) / (t1 - t0)
            q = (1.0 - w) * self._jq[before] + w * self._jq[after]
            self.stats.interpolated += 1
            return MatchedTcp(ts, q, s.xyz, s.sigma, "interpolated", max(ts - t0, t1 - ts))
        near = [j for j in (before, after) if j is not None]
        j = min(near, key=lambda k: abs(self._jt[k] - ts))
        if abs(self._jt[j] - ts) <= tol:
            self.stats.nearest += 1
            return MatchedTcp(ts, self._jq[j].copy(), s.xyz, s.sigma, "nearest", abs(self._jt[j] - ts))
        self._unmatched("gap")
        return None
