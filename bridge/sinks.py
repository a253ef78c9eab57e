"""Sinks of the sample stream, chosen by the output's extension: ``.csv`` and ``.jsonl`` (also
``.json``, ``.ndjson``) logs (:class:`TableSink`, the writer thread of
:class:`~armtwin.bridge.log.SampleLog`), ``.mcap`` files for Foxglove and ROS 2 tools
(:class:`~armtwin.bridge.mcap_sink.McapSink`, optional extra ``armtwin[ros]``). Several at once:
``open_sinks(["run.csv", "run.mcap"])``.

Every sink follows :class:`~armtwin.bridge.stream.Sink`: ``open(info)`` before the first sample
(a CSV's header holds the robot's joint names), ``put`` never blocks, ``close`` drains and
fsyncs. A CSV or JSON-lines log holds samples; observations (TCP measurements) go to an MCAP
file's ``/armtwin/tcp_measured`` (a measurement CSV is written by ``measure -o``).
"""
from __future__ import annotations

import os

from armtwin.errors import ArmtwinError

from .log import SampleLog, sample_columns
from .stream import RunInfo, Sample

#: file extension -> sink format
SINK_FORMATS = {".csv": "csv", ".jsonl": "jsonl", ".json": "jsonl", ".ndjson": "jsonl", ".mcap": "mcap"}


def sink_format(path) -> str:
    """``csv``, ``jsonl`` or ``mcap`` from the file name; ArmtwinError for anything else."""
    ext = os.path.splitext(str(path))[1].lower()
    fmt = SINK_FORMATS.get(ext)
    if fmt is None:
        raise ArmtwinError(f"cannot tell the log format of {path}; expected a .csv, .jsonl or .mcap file name")
    return fmt


class TableSink:
    """A CSV or JSON-lines log of samples (one row per sample, :meth:`Sample.row`): the file is
    opened when the run starts, its columns are the robot's joint names and the sample fields
    (:func:`~armtwin.bridge.log.sample_columns`). ``truncate`` starts an existing file afresh
    (else it is appended to, and a CSV's header must match)."""

    wants_links = False

    def __init__(self, path, *, truncate: bool = False, maxsize: int = 4096, fmt: str | None = None):
        self.path = str(path)
        self.fmt = fmt or sink_format(self.path)
        if self.fmt not in ("csv", "jsonl"):
            raise ArmtwinError(f"a table log is .csv or .jsonl; got {self.path}")
        self.name = self.path
        self.truncate = truncate
        self.maxsize = maxsize
        self.log: SampleLog | None = None
        self.skipped = 0

    @property
    def dropped(self) -> int:
        return 0 if self.log is None else self.log.dropped

    def open(self, info: RunInfo) -> None:
        self.log = SampleLog(self.path, self.fmt, columns=sample_columns(info.joint_names), maxsize=self.maxsize,
                             truncate=self.truncate)

    def put(self, item) -> bool:
        if self.log is None:
            raise ArmtwinError(f"log {self.path} was not opened")
        if not isinstance(item, Sample):
            self.skipped += 1
            return True
        return self.log.put(item)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()


def open_sink(path, *, truncate: bool = False, maxsize: int = 4096):
    """The sink for ``path`` by its extension (not opened yet)."""
    fmt = sink_format(path)
    if fmt == "mcap":
        from .mcap_sink import McapSink

        return McapSink(path, truncate=truncate, maxsize=maxsize)
    return TableSink(path, truncate=truncate, maxsize=maxsize, fmt=fmt)


def open_sinks(paths, *, truncate: bool = False, maxsize: int = 4096) -> list:
    """One sink per path (each format by its extension; two paths naming one file are refused)."""
    sinks, seen = [], {}
    for p in paths or ():
        key = os.path.realpath(str(p))
        if key in seen:
            raise ArmtwinError(f"{p} and {seen[key]} name the same log file; expected one path per log")
        seen[key] = str(p)
        sinks.append(open_sink(p, truncate=truncate, maxsize=maxsize))
    return sinks
