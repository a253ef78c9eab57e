"""The serial gripper (open / close) of the original system, on the same line protocol as
the Makeblock firmware (``GRIP OPEN|CLOSE|STATE`` answered by ``GRIP OPEN|CLOSED``)."""
from __future__ import annotations

from .errors import BridgeFault
from .makeblock import SerialLink


class SerialGripper:
    """A gripper behind armtwin firmware; ``with SerialGripper(port) as g: g.close_grip()``."""

    def __init__(self, port: str, **link_options):
        self.link = SerialLink(port, **link_options)

    def connect(self) -> None:
        self.link.open()

    def _grip(self, arg: str) -> str:
        reply = self.link.request("GRIP", arg)
        if self.link.rebooted:
            self.link.rebooted = False
            raise BridgeFault("rehome", f"the gripper board on {self.link.port} restarted; "
                                        "its state is unknown, send open or close again")
        if reply is None:
            raise BridgeFault("timeout", f"gripper on {self.link.port} did not answer GRIP {arg}")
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
        self.link.close()

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()
