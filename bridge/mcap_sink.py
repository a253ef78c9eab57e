"""An MCAP file of the stream that Foxglove and ROS 2 tools open (``rosbags``, ``ros2 bag``):
profile ``ros2``, every channel a ROS 2 type in CDR (:mod:`armtwin.bridge.rosmsg`), stamps in
Unix nanoseconds, zstd-compressed chunks, and a metadata record ``armtwin`` (robot, joint names,
command, time base, the Unix time of the start).

Written in place by a writer thread (:class:`~armtwin.bridge.log.QueuedWorker`): the file is
flushed after every chunk, and :meth:`McapSink.close` (which every exit path calls: Ctrl-C and
SIGTERM included) drains the queue and writes the index and footer. An MCAP file cannot be
appended to: an existing one is an error unless ``truncate`` (``--force``) starts it afresh.
"""
from __future__ import annotations

import os
import time

from armtwin.errors import ArmtwinError

from .log import LogWriteError, QueuedWorker
from .stream import Estimate, Observation, RunInfo, Sample, utc_text

#: bytes of messages per chunk: a crash that skips close() loses at most this much
CHUNK_BYTES = 256 * 1024
#: how the time stamps of an armtwin MCAP file are to be read (its ``armtwin`` metadata)
TIME_BASE = "Unix time (ns): when the joints were measured, on the backend's clock anchored to the wall clock at the start"


def import_mcap_writer():
    try:
        from mcap.writer import CompressionType, Writer
    except ImportError:
        raise ArmtwinError("writing MCAP needs the mcap package; install it with: pip install 'armtwin[ros]'") from None
    return Writer, CompressionType


class McapSink(QueuedWorker):
    """The stream into an MCAP file at ``path`` (see the module docstring)."""

    wants_links = True

    def __init__(self, path, *, truncate: bool = False, maxsize: int = 4096, chunk_size: int = CHUNK_BYTES):
        self.path = str(path)
        self.name = self.path
        self.truncate = truncate
        self.maxsize = int(maxsize)
        self.chunk_size = int(chunk_size)
        self.written = 0            # samples and observations encoded into the file
        self.messages = 0
        self.dropped = 0
        self.error = None
        self.closed = False
        self._reported = False
        self._f = None
        self._writer = None

    def open(self, info: RunInfo) -> None:
        from .rosmsg import RosEncoder

        Writer, CompressionType = import_mcap_writer()
        encoder = RosEncoder(info)               # raises the extra's message without rosbags
        if os.path.exists(self.path) and os.path.isfile(self.path) and not self.truncate:
            raise ArmtwinError(f"{self.path} exists and an MCAP file cannot be appended to; expected a new path, "
                               "or --force to start it afresh")
        try:
            self._f = open(self.path, "wb")
        except OSError as exc:
            raise ArmtwinError(f"cannot write MCAP {self.path}: {exc.strerror or exc}") from None
        try:
            w = Writer(self._f, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
            w.start(profile="ros2", library="armtwin")
            self._channels: dict[str, int] = {}
            for ch in encoder.channels:
                sid = w.register_schema(ch.type, "ros2msg", ch.schema.encode())
                self._channels[ch.topic] = w.register_channel(ch.topic, "cdr", sid)
            self._seq = dict.fromkeys(self._channels, 0)
            w.add_metadata("armtwin", {"robot": info.robot, "joint_names": ",".join(info.joint_names),
                                       "joint_types": ",".join(info.joint_types), "command": info.command,
                                       "time_base": TIME_BASE, "start_unix": repr(float(info.start_unix)),
                                       "start_utc": utc_text(info.start_unix)})
            self._writer, self._encoder = w, encoder
            self._add(encoder.start())
            self._f.flush()
        except OSError as exc:
            self._f.close()
            raise ArmtwinError(f"cannot write MCAP {self.path}: {exc.strerror or exc}") from None
        self.start_worker(self.maxsize, "mcap-sink")

    def _add(self, messages) -> None:
        w = self._writer
        assert w is not None
        for topic, data, ns in messages:
            cid = self._channels[topic]
            self._seq[topic] += 1
            w.add_message(cid, log_time=ns, data=data, publish_time=ns, sequence=self._seq[topic])
            self.messages += 1

    def handle(self, items: list) -> None:
        enc = self._encoder
        for item in items:
            if isinstance(item, Sample):
                self._add(enc.sample(item))
            elif isinstance(item, Observation):
                self._add(enc.observation(item))
            elif isinstance(item, Estimate):
                self._add(enc.estimate(item))
            self.written += 1
            time.sleep(0)            # hand the interpreter back to the control loop between samples
        assert self._f is not None
        self._f.flush()

    def failure(self) -> LogWriteError:
        self._reported = True
        why = getattr(self.error, "strerror", None) or self.error
        return LogWriteError(f"writing MCAP {self.path} failed ({why}); {self.written} samples were encoded before "
                             "it; the arm was stopped (expected room on the device for the recording)")

    def close(self) -> None:
        """Drain the queue, write the index and footer, fsync and close (idempotent)."""
        if self.closed or self._writer is None or self._f is None:
            self.closed = True
            return
        self.closed = True
        self.stop_worker()
        writer, f = self._writer, self._f

        def finish() -> None:
            writer.finish()
            f.flush()
            os.fsync(f.fileno())

        self.close_file(f, finish)
