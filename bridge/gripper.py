"""Grippers behind one small interface (``open_grip()``, ``close_grip()``, ``state()``, each
returning the state the device reports, ``"OPEN"`` or ``"CLOSED"``):

- :class:`SerialGripper`: the original system's serial gripper board (the firmware built with
  ``pio run -e gripper``), on its own port, speaking the Makeblock line protocol
  (``GRIP OPEN|CLOSE|STATE`` answered by ``GRIP OPEN|CLOSED``);
- :class:`LinkGripper`: the same commands over a link that is already open — a Makeblock board
  that also drives the gripper (the firmware emulator with ``gripper=True``);
- :class:`SimGripper`: the simulated arm's gripper: it takes time to close and open, and grasps
  an object of the simulated world when the arm's true TCP is on it.

:func:`open_gripper` picks the right one for a backend.
"""
from __future__ import annotations

import numpy as np

from .errors import BridgeFault
from .makeblock import SerialLink


class LinkGripper:
    """The gripper commands over an open :class:`SerialLink` (not closed by :meth:`close`)."""

    def __init__(self, link: SerialLink):
        self.link = link

    def connect(self) -> None:
        if self.link.ser is None:
            self.link.open()

    def _grip(self, arg: str) -> str:
        reply = self.link.request("GRIP", arg)
        if self.link.rebooted:
            self.link.rebooted = False
            raise BridgeFault("rehome", f"the gripper board on {self.link.port} restarted; "
                                        "its state is unknown, send open or close again")
        if reply is None:
            raise BridgeFault("timeout", f"gripper on {self.link.port} did not answer GRIP {arg}")
        if reply.verb == "ERR" and reply.args[:1] == ("UNKNOWN",):
            raise BridgeFault("device", f"the board on {self.link.port} drives no gripper (it answered GRIP with "
                                        "ERR UNKNOWN); flash the gripper board (pio run -e gripper) and pass "
                                        "--gripper-port")
        if reply.verb != "GRIP" or len(reply.args) != 1:
            raise BridgeFault("device", f"gripper answered GRIP {arg} with {' '.join((reply.verb,) + reply.args)}")
        return reply.args[0]

    def open_grip(self) -> str:
        """Open; returns the state the firmware reports (``OPEN``)."""
        return self._grip("OPEN")

    def close_grip(self) -> str:
        """Close; returns the state the firmware reports (``CLOSED``)."""
        return self._grip("CLOSE")

    def state(self) -> str:
        return self._grip("STATE")

    def close(self) -> None:
        pass

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()


class SerialGripper(LinkGripper):
    """A gripper board on its own serial port; ``with SerialGripper(port) as g: g.close_grip()``."""

    def __init__(self, port: str, **link_options):
        super().__init__(SerialLink(port, **link_options))

    def connect(self) -> None:
        self.link.open()

    def close(self) -> None:
        self.link.close()


class SimGripper:
    """The gripper of a :class:`~armtwin.bridge.sim.SimBackend`: closing or opening takes
    ``actuation_s`` on the backend's clock; ``objects`` (K, 3) are positions in the simulated
    world — closing grasps the nearest within ``grasp_tolerance`` m of the arm's true TCP, which
    then carries it until the gripper opens. ``events`` lists what happened (``t`` on the
    backend's clock, ``action``, ``grasped``)."""

    def __init__(self, sim, *, objects=None, actuation_s: float = 0.3, grasp_tolerance: float = 0.01):
        self.sim = sim
        self.objects = [np.asarray(o, dtype=float) for o in (objects if objects is not None else [])]
        self.actuation_s = float(actuation_s)
        self.grasp_tolerance = float(grasp_tolerance)
        self._state = "OPEN"
        self.holding: int | None = None
        self.events: list[dict] = []

    def connect(self) -> None:
        pass

    def object_positions(self) -> list[np.ndarray]:
        """Where the objects are now (a held one is at the arm's true TCP)."""
        if self.holding is None:
            return list(self.objects)
        tcp = self.sim.true_tcp()
        return [tcp if i == self.holding else o for i, o in enumerate(self.objects)]

    def close_grip(self) -> str:
        self.sim.sleep(self.actuation_s)
        tcp = self.sim.true_tcp()
        grasped = None
        if self.objects and self.holding is None:
            d = [float(np.linalg.norm(o - tcp)) for o in self.objects]
            k = int(np.argmin(d))
            grasped = d[k] <= self.grasp_tolerance
            self.holding = k if grasped else None
        self._state = "CLOSED"
        self.events.append({"t": self.sim.clock(), "action": "close", "grasped": grasped})
        return self._state

    def open_grip(self) -> str:
        self.sim.sleep(self.actuation_s)
        if self.holding is not None:
            self.objects[self.holding] = self.sim.true_tcp()
            self.holding = None
        self._state = "OPEN"
        self.events.append({"t": self.sim.clock(), "action": "open", "grasped": None})
        return self._state

    def state(self) -> str:
        return self._state

    def close(self) -> None:
        pass


def open_gripper(backend, *, port: str | None = None, objects=None, **link_options):
    """The gripper for ``backend`` (not connected): the simulated one for a sim backend, a
    :class:`SerialGripper` on ``port`` when given, else the Makeblock board's own link."""
    from .makeblock import MakeblockBackend
    from .sim import SimBackend

    if port:
        return SerialGripper(port, **link_options)
    if isinstance(backend, SimBackend):
        return SimGripper(backend, objects=objects)
    if isinstance(backend, MakeblockBackend):
        return LinkGripper(backend.link)
    raise BridgeFault("no-device", f"the {type(backend).__name__} has no gripper of its own; pass --gripper-port DEV "
                                   "(a serial gripper board flashed with 'pio run -e gripper')")
