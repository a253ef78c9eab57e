"""The stream live in Foxglove: a Foxglove WebSocket server (foxglove-sdk, subprotocol
``foxglove.websocket.v1``) on the loopback interface with the channels of an MCAP file
(:mod:`armtwin.bridge.rosmsg`: ROS 2 types, CDR), while the arm runs.

In the Foxglove app: *Open connection* -> *Foxglove WebSocket* -> ``ws://127.0.0.1:PORT``. The
URDF, the scene and the latest sample's messages are sent again every :data:`RESEND_S` seconds,
so a client that connects late still sees the arm among its obstacles (a server listener that
resent them on subscription would call into Python from the server's thread while it holds its
subscription lock, and deadlock against a thread logging a message). Encoding runs on the
sink's own thread (:class:`~armtwin.bridge.log.QueuedWorker`); the server keeps a bounded
backlog per client and drops a slow client's oldest messages, never the loop's.
"""
from __future__ import annotations

import threading
import time

from armtwin.errors import ArmtwinError

from .log import QueuedWorker
from .stream import Estimate, Observation, RunInfo, Sample

#: the Foxglove WebSocket default port
DEFAULT_PORT = 8765
HOST = "127.0.0.1"
#: seconds between resending the latched messages (URDF, scene) and the latest sample
RESEND_S = 1.0


def import_foxglove():
    try:
        import foxglove
    except ImportError:
        raise ArmtwinError("the live Foxglove server needs foxglove-sdk; install it with: pip install 'armtwin[ros]'") \
            from None
    return foxglove


class LiveSink(QueuedWorker):
    """A Foxglove WebSocket server on ``127.0.0.1:port`` (0: any free port; :attr:`port` tells
    which) serving the stream; ``announce(url)`` is called once it listens."""

    wants_links = True

    def __init__(self, port: int = DEFAULT_PORT, *, maxsize: int = 1024, name: str = "armtwin", announce=None):
        if not 0 <= int(port) <= 65535:
            raise ArmtwinError(f"the Foxglove port must be 0..65535 (0 = any free port); got {port}")
        self.requested_port = int(port)
        self.port: int | None = None
        self.server_name = name
        self.announce = announce
        self.name = f"foxglove:{port}"
        self.maxsize = int(maxsize)
        self.dropped = 0
        self.error = None
        self.sent = 0
        self._server = None
        self._stop = threading.Event()
        self._latched: list = []
        self._last: dict = {}

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}"

    def open(self, info: RunInfo) -> None:
        from .rosmsg import RosEncoder

        fg = import_foxglove()
        self._encoder = RosEncoder(info)
        ctx = self._context = fg.Context()     # kept: the server and the channels live in it
        self._channels = {ch.topic: fg.Channel(ch.topic, message_encoding="cdr", context=ctx,
                                               schema=fg.Schema(name=ch.type, encoding="ros2msg",
                                                                data=ch.schema.encode()))
                          for ch in self._encoder.channels}
        try:
            self._server = fg.start_server(name=self.server_name, host=HOST, port=self.requested_port, context=ctx)
        except Exception as exc:          # a busy port, no permission
            raise ArmtwinError(f"cannot start the Foxglove server on {HOST}:{self.requested_port} ({exc}); expected "
                               "a free port (--foxglove 0 picks one)") from None
        port = self._server.port
        self.port = int(port() if callable(port) else port)
        self.name = f"foxglove:{self.port}"
        try:
            self._latched = self._encoder.start()
            self._log(self._latched)
        except BaseException:
            self._server.stop()
            self._server = None
            raise
        self._resender = threading.Thread(target=self._resend_loop, name="foxglove-resend", daemon=True)
        self._resender.start()
        self.start_worker(self.maxsize, "foxglove-live")
        if self.announce is not None:
            self.announce(self.url)

    def _log(self, messages) -> None:
        for topic, data, ns in messages:
            self._channels[topic].log(data, log_time=ns)
            self.sent += 1

    def _resend_loop(self) -> None:
        while not self._stop.wait(RESEND_S):
            self._log(self._latched)
            self._log(list(self._last.values()))

    def handle(self, items: list) -> None:
        enc = self._encoder
        for item in items:
            if isinstance(item, Sample):
                messages = enc.sample(item)
            elif isinstance(item, Observation):
                messages = enc.observation(item)
            elif isinstance(item, Estimate):
                messages = enc.estimate(item)
            else:
                continue
            self._log(messages)
            for m in messages:
                self._last[m[0]] = m
            time.sleep(0)            # hand the interpreter back to the control loop between samples

    def close(self) -> None:
        """Send what is queued, then stop the server (idempotent)."""
        if self._server is None:
            return
        try:
            self.stop_worker()
        finally:
            self._stop.set()
            self._resender.join()
            server, self._server = self._server, None
            server.stop()
