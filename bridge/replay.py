"""A recorded run as if the arm were attached: the ``replay`` backend.

:class:`ReplayBackend` reads the joint states of a recording (an armtwin CSV / JSON-lines log or
MCAP file, or a ROS 2 bag with ``/joint_states``; :func:`armtwin.identify.recording.read_joint_track`)
and serves them through the backend protocol of :mod:`armtwin.bridge.backend`. Its clock starts
at the first recorded sample and its :attr:`~ReplayBackend.epoch` is that sample's Unix time,
so a mirrored sample carries its recorded stamp: the twin's verdict on a recorded collision
is reported at the time it happened. With ``realtime`` the recording plays at its own pace
(``speed`` times faster), and a gap in it reads as stale feedback, as it did then; without, every
recorded sample is read exactly once, as fast as the loop asks. After the last sample
:attr:`~ReplayBackend.finished` is True (mirroring ends there). A recording cannot be commanded:
:meth:`~ReplayBackend.write` raises ``BridgeFault('command')``.
"""
from __future__ import annotations

import time

import numpy as np

from armtwin.errors import ArmtwinError

from .backend import BaseBackend, JointState
from .errors import BridgeFault


class ReplayBackend(BaseBackend):
    """Replays the joint states of ``path`` for the robot ``ps`` (see the module docstring)."""

    def __init__(self, ps, path, *, topic: str = "/joint_states", realtime: bool = True, speed: float = 1.0):
        if not path:
            raise ArmtwinError("the replay backend needs a recording; pass --log FILE (an armtwin .csv/.jsonl/.mcap "
                               "log or a ROS 2 bag)")
        if not speed > 0 or not np.isfinite(speed):
            raise ArmtwinError(f"the replay speed must be a finite number > 0; got {speed}")
        self.ps = ps
        self.path = str(path)
        self.topic = topic
        self.realtime = bool(realtime)
        self.speed = float(speed)
        self.n_joints = len(ps.family.joint_names)
        self.track = None
        self.finished = False
        self._i = -1
        self._t0 = 0.0
        self._vt = 0.0

    @property
    def epoch(self) -> float | None:
        """Unix time at which this backend's clock reads 0: the first recorded sample."""
        return None if self.track is None else float(self.track.t[0])

    def connect(self) -> None:
        from armtwin.identify.recording import read_joint_track

        self.track = read_joint_track(self.path, self.ps.family.joint_names, topic=self.topic)
        self._rel = self.track.t - self.track.t[0]
        self._i = -1
        self.finished = False
        self._t0 = time.monotonic()
        self._vt = 0.0
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def clock(self) -> float:
        if self.realtime:
            return (time.monotonic() - self._t0) * self.speed
        return self._vt

    def sleep(self, dt: float) -> None:
        if dt <= 0:
            return
        if self.realtime:
            time.sleep(dt / self.speed)
        else:
            self._vt += dt

    def _state(self, i: int) -> JointState:
        tr = self.track
        assert tr is not None
        return JointState(float(self._rel[i]), tr.q[i].copy(), None, int(tr.seq[i]), bool(tr.valid[i]),
                          tuple(f for f in tr.flags[i] if f not in ("stale", "outside-limits", "non-finite")))

    def read(self) -> JointState:
        if not self.connected or self.track is None:
            raise BridgeFault("disconnected", "the replay is not connected; call connect() first")
        n = len(self.track)
        if self.realtime:
            i = int(np.searchsorted(self._rel, self.clock(), side="right")) - 1
            self._i = max(0, min(i, n - 1), self._i)
        else:
            self._i = min(self._i + 1, n - 1)
            self._vt = max(self._vt, float(self._rel[self._i]))    # the clock is at the sample's time
        if self._i >= n - 1:
            self.finished = True
        return self._state(self._i)

    def write(self, q_target) -> None:
        raise BridgeFault("command", f"a replayed recording ({self.path}) cannot be commanded; expected a command "
                                     "that only reads the arm (mirror)")

    def stop(self) -> None:
        pass
