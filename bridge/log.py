"""Sample log: a writer thread behind a bounded queue, CSV or line-delimited JSON.

The loop that produces samples never blocks on the disk: :meth:`SampleLog.put` drops a sample
(and counts it) when the queue is full. The queue is a ``collections.deque`` polled by the
writer, not a ``queue.Queue``: a Ctrl-C or SIGTERM raised in the producer while it held the
Queue's lock would leave the lock taken and hang :meth:`close` forever. The writer flushes after every batch it drains, so a
Ctrl-C or a crash of the producer loses nothing that was already handed over; :meth:`close`
drains the queue, flushes and fsyncs. A log is a stream, so it is appended to (not written
atomically; ``truncate`` starts it afresh); a CSV log starts with its header and an existing CSV
log must have the same one. Text cells are quoted by the csv module, JSON lines are strict JSON
(a non-finite number is ``null``).

When the disk fills up (or any write fails) the writer stops and the next :meth:`put` raises
:class:`LogWriteError`, one line saying how many samples reached the file: the loop that logs
stops the arm on its way out.

The thread and its queue are :class:`QueuedWorker`, shared by every sink of the sample stream
(:mod:`armtwin.bridge.sinks`: CSV and JSON-lines logs of :class:`~armtwin.bridge.stream.Sample`
objects, MCAP files, the live Foxglove server).
"""
from __future__ import annotations

from typing import Any, Sequence

import collections
import csv
import errno
import io
import json
import os
import threading
import time

from armtwin.errors import ArmtwinError
from armtwin.values import json_safe


class LogWriteError(ArmtwinError):
    """Writing the sample log failed (a full disk, an I/O error); the message counts what was written."""

#: the columns after the joints in a sample log (the row of :class:`~armtwin.bridge.stream.Sample`)
SAMPLE_FIELDS = ("x", "y", "z", "t", "seq", "valid", "age", "collision", "flags")


def sample_columns(joint_names: Sequence[str]) -> tuple[str, ...]:
    """The CSV columns of a sample log for a robot with ``joint_names``: each joint by name (the
    measured value), ``x, y, z, t, seq, valid, age, collision, flags``, each command as
    ``<name>_cmd`` and ``contacts`` (``a-b`` pairs, ``|``-separated). A joint named like another
    column is refused."""
    names = tuple(str(n) for n in joint_names)
    fixed = SAMPLE_FIELDS + tuple(f"{n}_cmd" for n in names) + ("contacts",)
    clash = [n for n in names if n in fixed] or [n for n in names if names.count(n) > 1]
    if clash:
        raise ArmtwinError(f"joint name {clash[0]!r} is used twice or names another log column; expected joint "
                           f"names other than {', '.join(SAMPLE_FIELDS)}")
    return names + fixed


#: CSV columns of a log of dict samples of the built-in (three-joint) robots, keyed by their joint names
SAMPLE_COLUMNS = ("joint1", "joint2", "joint3") + SAMPLE_FIELDS

#: how often the writer looks for queued samples (s)
POLL_S = 0.01


def log_format(path: str, fmt: str | None = None) -> str:
    """``csv`` or ``jsonl``, from ``fmt`` or the file suffix (.csv / .jsonl / .json / .ndjson)."""
    if fmt is None:
        ext = os.path.splitext(str(path))[1].lower()
        fmt = {".csv": "csv", ".jsonl": "jsonl", ".json": "jsonl", ".ndjson": "jsonl"}.get(ext)
        if fmt is None:
            raise ArmtwinError(f"cannot tell the log format of {path}; expected a .csv or .jsonl file name")
    if fmt not in ("csv", "jsonl"):
        raise ArmtwinError(f"log format must be csv or jsonl; got {fmt!r}")
    return fmt


def _csv_cell(v) -> str:
    """A CSV cell: numbers as they are, text (flags, which a device may name) through
    :func:`armtwin.text.csv_text` (no formula for a spreadsheet, control characters escaped)."""
    from armtwin.text import csv_text

    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, (float, int)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return csv_text("|".join(str(x) for x in v))
    return csv_text(v)


class QueuedWorker:
    """A worker thread behind a bounded queue: :meth:`put` never blocks (an item that finds
    ``maxsize`` queued is dropped and counted in ``dropped``); the thread hands batches of up to
    ``batch`` items to :meth:`handle`; the first exception there is kept in ``error`` and stops
    the thread (the next :meth:`put` raises :meth:`failure`); :meth:`stop_worker` drains what
    was queued and joins the thread."""

    batch = 64
    dropped = 0
    error: BaseException | None = None

    def start_worker(self, maxsize: int, name: str) -> None:
        self.maxsize = int(maxsize)
        self.dropped = 0
        self.error = None
        self._pending: collections.deque = collections.deque()    # append / popleft are atomic
        self._closing = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def handle(self, items: list) -> None:
        raise NotImplementedError

    def failure(self) -> BaseException:
        return self.error or RuntimeError("worker failed")

    def put(self, item: Any) -> bool:
        """Queue one item; False (and counted in ``dropped``) if the queue is full. Raises
        :meth:`failure` once the worker has failed."""
        if self.error is not None:
            self.dropped += 1
            raise self.failure()
        if len(self._pending) >= self.maxsize:
            self.dropped += 1
            return False
        self._pending.append(item)
        return True

    def _run(self) -> None:
        while True:
            closing = self._closing              # read first: whatever was queued before is drained below
            items = []
            while self._pending and len(items) < self.batch:
                items.append(self._pending.popleft())
            if not items:
                if closing:
                    return
                time.sleep(POLL_S)
                continue
            try:
                self.handle(items)
            except BaseException as exc:         # disk full etc.: the next put() reports it
                self.error = exc
                return

    def stop_worker(self) -> None:
        """Drain the queue and join the thread."""
        self._closing = True
        self._thread.join()

    def close_file(self, f, finish) -> None:
        """After :meth:`stop_worker`: ``finish()`` (flush, fsync), then close ``f`` whatever
        happened, keeping the first error; raises :meth:`failure` if writing failed and no
        :meth:`put` has said so yet (``_reported``)."""
        try:
            finish()
        except OSError as exc:
            self.error = self.error or exc
        finally:
            try:
                f.close()
            except OSError as exc:
                self.error = self.error or exc
        if self.error is not None and not getattr(self, "_reported", False):
            raise self.failure()


class SampleLog(QueuedWorker):
    """Log samples to ``path`` from a background thread (``maxsize`` queued at most): dicts, or
    objects with a ``row()`` dict (a :class:`~armtwin.bridge.stream.Sample`, turned into its row on
    the writer thread). ``truncate``: start the file afresh instead of appending to it."""

    def __init__(self, path: Any, fmt: str | None = None, *, columns: Sequence[str] = SAMPLE_COLUMNS, maxsize: int = 4096,
                 truncate: bool = False):
        self.path = str(path)
        self.fmt = log_format(self.path, fmt)
        self.columns = tuple(columns)
        self.dropped = 0
        self.written = 0          # lines handed to the file
        self.flushed = 0          # lines the file accepted whole
        self.error: BaseException | None = None
        self._reported = False
        header = ",".join(self.columns)
        try:
            # unbuffered bytes: what write() accepted is in the file, nothing waits in a buffer
            self._f = open(self.path, "ab", buffering=0)
        except OSError as exc:
            raise ArmtwinError(f"cannot write log {self.path}: {exc.strerror or exc}") from None
        self._regular = os.path.isfile(self.path)
        regular = self._regular
        if regular:          # one run per log: a second one (even with --force) must not cut or interleave it
            import fcntl

            try:
                fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                self._f.close()
                raise ArmtwinError(f"log {self.path} is being written by another run; expected one run per log "
                                   "(wait for it to finish or choose another --log file)") from None
            if truncate:
                os.ftruncate(self._f.fileno(), 0)
        exists = regular and not truncate and os.path.getsize(self.path) > 0
        if exists and self.fmt == "csv":
            with open(self.path, encoding="utf-8-sig") as f:
                first = f.readline().strip()
            if first != header:
                self._f.close()
                raise ArmtwinError(f"log {self.path} exists with header {first!r}; expected {header!r} "
                                   "(choose another --log file)")
        self._good = self._end()
        try:
            if self.fmt == "csv" and not exists:
                self._write((header + "\n").encode("utf-8"))
        except OSError as exc:
            self._f.close()
            raise ArmtwinError(f"cannot write log {self.path}: {exc.strerror or exc}") from None
        self.closed = False
        self.start_worker(maxsize, "sample-log")

    def failure(self) -> LogWriteError:
        self._reported = True
        why = getattr(self.error, "strerror", None) or self.error
        return LogWriteError(f"writing log {self.path} failed ({why}); {self.flushed} samples were written "
                             f"before it, {self.written - self.flushed + self.dropped} were lost; the arm was "
                             "stopped (expected room on the device for the log)")

    def _line(self, sample) -> str:
        if not isinstance(sample, dict):
            sample = sample.row()
        if self.fmt == "jsonl":
            return json.dumps(json_safe(sample), separators=(",", ":"), allow_nan=False) + "\n"
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_csv_cell(sample.get(c, "")) for c in self.columns])
        return buf.getvalue()

    def _end(self) -> int:
        try:
            return os.lseek(self._f.fileno(), 0, os.SEEK_END)
        except OSError:          # a pipe or device
            return 0

    def _write(self, data: bytes) -> None:
        """All of ``data`` or an OSError; after an error the file is cut back to its last complete
        line (a regular file), so a full disk leaves complete lines only."""
        view = memoryview(data)
        try:
            while view:
                n = self._f.write(view)
                if not n:
                    raise OSError(28, "No space left on device")
                view = view[n:]
        except OSError:
            if self._regular:
                try:
                    os.ftruncate(self._f.fileno(), self._good)
                except OSError:
                    pass
            raise
        self._good += len(data)

    def handle(self, items: list) -> None:
        lines = [self._line(item) for item in items]     # a few KB per write: what fits is kept
        self.written += len(lines)
        self._write("".join(lines).encode("utf-8"))
        self.flushed += len(lines)

    def close(self) -> None:
        """Drain the queue, flush, fsync and close (idempotent). Raises :class:`LogWriteError`
        if writing failed and no :meth:`put` has said so yet."""
        if self.closed:
            return
        self.closed = True
        self.stop_worker()

        def fsync() -> None:
            try:
                os.fsync(self._f.fileno())
            except OSError as exc:
                if exc.errno != errno.EINVAL:           # EINVAL: fsync on a pipe or device
                    raise

        self.close_file(self._f, fsync)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
