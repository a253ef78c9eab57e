"""Running many independent tasks on a Dask cluster, or one after another in this process
(optional extra ``armtwin[cluster]``: ``dask[distributed]``, imported only here, on first use).

- :func:`open_client` gives a client: a ``LocalCluster`` of ``workers`` processes on this machine
  (one thread each: a PyBullet client is not shared between threads), or an existing cluster's
  scheduler at ``tcp://HOST:PORT`` (what dask-jobqueue or dask-kubernetes start on a lab's
  cluster), or the scheduler a scheduler file names (``dask scheduler --scheduler-file FILE``,
  as dask-mpi and batch jobs use). Leaving the block closes what it started.
- :func:`run_tasks` maps a function over tasks and yields ``(index, result)`` as results
  arrive, with one progress bar over all tasks. ``client.map`` would run identical inputs once
  (tasks are pure by default), so tasks are submitted ``pure=False``; a task whose worker dies is
  rescheduled by the scheduler, one that raises is retried :data:`RETRIES` times — but not for
  an :class:`ArmtwinError` (bad input fails the same way every time: it comes back at once). A lost
  scheduler, or a worker that keeps dying on a task, is one :class:`ArmtwinError` and the caller
  writes nothing. The caller combines results by index, so what it builds does not depend on
  which worker finished first.
"""

from __future__ import annotations

import logging
import os
import re
import sys
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence, cast

from armtwin.errors import ArmtwinError

__all__ = ["INSTALL", "RETRIES", "check_address", "import_distributed", "open_client", "run_tasks",
           "scheduler_address"]

INSTALL = "install it with: pip install 'armtwin[cluster]'"
#: times a task that raised is run again before its error counts
RETRIES = 2
#: seconds to reach a scheduler (and for a LocalCluster to start its workers)
CONNECT_TIMEOUT = 20.0
_ADDRESS = re.compile(r"^(tcp|tls)://[^\s:/]+:\d{1,5}$")


def import_distributed():
    """The ``distributed`` module, or an ArmtwinError naming the extra to install."""
    try:
        import distributed
    except ImportError:
        raise ArmtwinError(f"running fills on a Dask cluster needs dask[distributed]; {INSTALL}") from None
    return distributed


def check_address(address: str) -> str:
    """A scheduler address ``tcp://HOST:PORT`` (or ``tls://``), or an ArmtwinError."""
    if not isinstance(address, str) or not _ADDRESS.match(address) or not 0 < int(address.rsplit(":", 1)[1]) < 65536:
        raise ArmtwinError(f"--scheduler {address!r}: expected a Dask scheduler address tcp://HOST:PORT "
                           "(e.g. tcp://127.0.0.1:8786) or a scheduler file (dask scheduler --scheduler-file FILE)")
    return address


def scheduler_address(value: str, timeout: float = CONNECT_TIMEOUT) -> str:
    """``value`` as a scheduler address: an address itself, or the ``address`` in a scheduler
    file (JSON, written by ``dask scheduler --scheduler-file``; waited for up to ``timeout`` s,
    since a scheduler started in the background writes it a moment later)."""
    import json
    import time

    import os

    if not isinstance(value, str) or "://" in value or not value.strip() or \
            (re.match(r"^[\w.\-\[\]]+:\d+$", value) and not os.path.exists(value)):    # host:port without tcp://
        return check_address(value)
    deadline = time.monotonic() + timeout
    while True:
        try:
            with open(value, encoding="utf-8") as fh:
                address = json.load(fh)["address"]
            break
        except FileNotFoundError:
            if time.monotonic() > deadline:
                raise ArmtwinError(f"--scheduler {value}: no such scheduler file after {timeout:g} s; expected an "
                                   "address tcp://HOST:PORT or the file 'dask scheduler --scheduler-file' writes") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:     # also a file still being written
            if time.monotonic() > deadline:
                raise ArmtwinError(f"--scheduler {value}: not a Dask scheduler file ({type(exc).__name__}); "
                                   "expected JSON with the scheduler's address") from None
        time.sleep(0.05)
    return check_address(address)


@contextmanager
def _quiet_logs(quiet: bool):
    """distributed logs reconnect attempts and worker restarts (with tracebacks) on stderr; a
    command reports them as one error line instead."""
    if not quiet:
        yield
        return
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] in ("distributed", "tornado", "asyncio")]
    loggers = [logging.getLogger(n) for n in {"distributed", "tornado", "asyncio", *names}]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


@contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None, *, quiet: bool = False,
                timeout: float = CONNECT_TIMEOUT) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler`` (an address) or on a new LocalCluster of
    ``workers`` processes (default: the cores). ``quiet`` silences distributed's own logging
    while the block runs (the command line does; its errors are one line); ``timeout``: seconds
    to reach the scheduler."""
    if scheduler is not None and workers is not None:
        raise ArmtwinError("give either --workers (a cluster on this machine) or --scheduler (an existing one), not both")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ArmtwinError(f"--workers must be a whole number >= 1; got {workers!r}")
    address = scheduler_address(scheduler, timeout) if scheduler is not None else None
    distributed = import_distributed()
    with _quiet_logs(quiet):
        cluster = client = None
        try:
            if address is None:
                # no dashboard; the scheduler's HTTP server (health checks) on a free port, so a busy
                # 8787 (another cluster, a notebook) is no "Port 8787 is already in use" warning
                cluster = distributed.LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                                   processes=True, dashboard_address=cast(Any, None),
                                                   scheduler_kwargs={"dashboard": False, "dashboard_address": ":0"},
                                                   silence_logs=logging.CRITICAL if quiet else logging.WARNING)
                client = distributed.Client(cluster, timeout=timeout)
            else:
                client = distributed.Client(address, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            _close(client, cluster)
            where = f"the Dask scheduler at {address}" if address else "a local Dask cluster"
            raise ArmtwinError(f"cannot reach {where} ({exc}); expected a running scheduler "
                               "(dask scheduler --host HOST --port PORT, and dask worker processes)") from None
        try:
            yield client
        finally:
            _close(client, cluster)


def _close(client, cluster) -> None:
    for thing in (client, cluster):
        if thing is None:
            continue
        try:
            thing.close(timeout=5) if thing is client else thing.close()
        except Exception:       # closing after a lost scheduler: there is nothing left to close
            pass


def _bar(total: int, progress, desc: str):
    show = sys.stderr.isatty() if progress is None else bool(progress)
    if not show or total == 0:
        return None
    from tqdm import tqdm

    # tasks are whole table fills: every one that ends is drawn
    return tqdm(total=total, unit="task", desc=desc, file=sys.stderr, leave=False, mininterval=0)


def run_tasks(fn: Callable, tasks: Sequence, client=None, *, progress=None, desc: str = "fills",
              **kwargs) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(tasks[index], **kwargs))`` for every task: on ``client`` (submitted at
    once) in the order results arrive, or (``client`` None) one after another in this process.
    ``progress``: None shows a tqdm bar over all tasks on a TTY. Errors: see the module docstring."""
    if client is None:
        return _serial(fn, list(tasks), progress, desc, kwargs)
    distributed = import_distributed()
    try:
        futures = client.map(_guarded, list(tasks), fn=fn, pure=False, retries=RETRIES, **kwargs)
    except (distributed.CancelledError, OSError) as exc:
        raise _lost(client, len(tasks), exc) from None
    return _gather(futures, client, progress, desc)


class _Failed:
    """An ArmtwinError raised on a worker, returned as a value (so Dask does not retry it)."""

    def __init__(self, message: str):
        self.message = message


def _guarded(task, fn, **kwargs):
    try:
        return fn(task, **kwargs)
    except ArmtwinError as exc:
        return _Failed(str(exc))


def _serial(fn, tasks, progress, desc, kwargs):
    bar = _bar(len(tasks), progress, desc)
    try:
        for i, task in enumerate(tasks):
            result = fn(task, **kwargs)
            if bar is not None:
                bar.update(1)
            yield i, result
    finally:
        if bar is not None:
            bar.close()


def _lost(client, n: int, exc) -> ArmtwinError:
    address = getattr(getattr(client, "scheduler", None), "address", "?")
    why = (str(exc).splitlines() or [type(exc).__name__])[0]
    why = why.split("reason:", 1)[1].strip(" .") if "reason:" in why else f"{type(exc).__name__}: {why}"
    return ArmtwinError(f"lost the Dask scheduler at {address} while {n} tasks ran ({why}); nothing was written")


def _gather(futures, client, progress, desc):
    distributed = import_distributed()
    from distributed.comm.core import CommClosedError

    lost = (distributed.CancelledError, CommClosedError)   # a lost scheduler cancels every future
    index = {f.key: i for i, f in enumerate(futures)}
    bar = _bar(len(futures), progress, desc)
    try:
        for future in distributed.as_completed(futures):
            try:
                result = future.result()
            except lost as exc:
                raise _lost(client, len(futures), exc) from None
            except distributed.KilledWorker as exc:
                raise ArmtwinError(f"a Dask worker died on task {index[future.key] + 1} of {len(futures)} every "
                                   f"time it ran ({exc}); nothing was written") from None
            if isinstance(result, _Failed):
                raise ArmtwinError(result.message)
            if bar is not None:
                bar.update(1)
            future.release()
            yield index[future.key], result
    finally:
        if bar is not None:
            bar.close()
        for future in futures:
            try:
                future.release()
            except Exception:
                pass
