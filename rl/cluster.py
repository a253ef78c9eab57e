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

**Trust.** Dask ships pickles: a scheduler and its workers run whatever this process sends and
send back whatever they like, so they must be trusted like code (docs/planning.md). What is
checked anyway, so that a wrong address, another service or a broken worker is one clear error:
the scheduler is reached within :data:`CONNECT_TIMEOUT` and must greet in Dask's protocol before
``distributed`` reads from it (:func:`probe_scheduler`: a silent port, an HTTP server, a TLS
port addressed as ``tcp://`` or garbage never make it allocate what a stranger's bytes claim);
``tls://`` addresses are supported (:func:`tls_security`); a scheduler file is read with a size
limit and never as a pipe or device; every result is checked by the caller's ``check`` before it
is yielded (the fills: type, shape, dtype and length, and a sample re-checked on this machine).
"""

from __future__ import annotations

import logging
import os
import re
import socket
import stat
import struct
import sys
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence, cast

from armtwin.errors import ArmtwinError

__all__ = ["CONNECT_TIMEOUT", "INSTALL", "RETRIES", "check_address", "import_distributed", "open_client",
           "probe_scheduler", "run_tasks", "scheduler_address", "tls_security"]

INSTALL = "install it with: pip install 'armtwin[cluster]'"
#: times a task that raised is run again before its error counts
RETRIES = 2
#: seconds to reach a scheduler and hear its greeting (and for a LocalCluster to start its workers)
CONNECT_TIMEOUT = 10.0
#: the largest scheduler file read (``dask scheduler --scheduler-file`` writes a few hundred bytes)
MAX_SCHEDULER_FILE_BYTES = 1 << 16
#: the largest first message a scheduler's greeting may announce (Dask's handshake: a few hundred bytes)
MAX_GREETING_BYTES = 1 << 20
_ADDRESS = re.compile(r"^(tcp|tls)://[^\s:/]+:\d{1,5}$")


def import_distributed() -> Any:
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


def _read_scheduler_file(path: str) -> str:
    """The text of a scheduler file: opened without blocking (a named pipe nobody writes never
    hangs), a regular file of at most :data:`MAX_SCHEDULER_FILE_BYTES`."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ArmtwinError(f"--scheduler {path} is a directory; expected the JSON file 'dask scheduler "
                               "--scheduler-file' writes")
        if not stat.S_ISREG(st.st_mode):
            raise ArmtwinError(f"--scheduler {path} is not a regular file (a device or pipe); expected the JSON file "
                               "'dask scheduler --scheduler-file' writes")
        if st.st_size > MAX_SCHEDULER_FILE_BYTES:
            raise ArmtwinError(f"--scheduler {path} is {st.st_size} bytes; a scheduler file holds at most "
                               f"{MAX_SCHEDULER_FILE_BYTES} (expected the JSON file 'dask scheduler --scheduler-file' "
                               "writes)")
        data = os.read(fd, MAX_SCHEDULER_FILE_BYTES + 1)
    finally:
        os.close(fd)
    return data.decode("utf-8")


def scheduler_address(value: str, timeout: float = CONNECT_TIMEOUT) -> str:
    """``value`` as a scheduler address: an address itself, or the ``address`` in a scheduler
    file (JSON, written by ``dask scheduler --scheduler-file``; waited for up to ``timeout`` s,
    since a scheduler started in the background writes it a moment later)."""
    import json
    import time

    if not isinstance(value, str) or "://" in value or not value.strip() or \
            (re.match(r"^[\w.\-\[\]]+:\d+$", value) and not os.path.exists(value)):    # host:port without tcp://
        return check_address(value)
    deadline = time.monotonic() + timeout
    while True:
        try:
            data = json.loads(_read_scheduler_file(value))
            address = data.get("address") if isinstance(data, dict) else None
            if not isinstance(address, str):        # whole JSON, but not a scheduler's: no use waiting
                raise ArmtwinError(f"--scheduler {value}: not a Dask scheduler file (no address text in it); "
                                   "expected JSON with the scheduler's address") from None
            break
        except FileNotFoundError:
            if time.monotonic() > deadline:
                raise ArmtwinError(f"--scheduler {value}: no such scheduler file after {timeout:g} s; expected an "
                                   "address tcp://HOST:PORT or the file 'dask scheduler --scheduler-file' writes") from None
        except RecursionError:
            raise ArmtwinError(f"--scheduler {value}: not a Dask scheduler file (JSON nested too deeply); expected JSON "
                               "with the scheduler's address") from None
        except (OSError, ValueError) as exc:   # also a file still being written: wait for the rest
            if time.monotonic() > deadline:
                raise ArmtwinError(f"--scheduler {value}: not a Dask scheduler file ({type(exc).__name__}); "
                                   "expected JSON with the scheduler's address") from None
        time.sleep(0.05)
    return check_address(address)


def tls_security(ca_file=None, cert=None, key=None):
    """A ``distributed.Security`` for a ``tls://`` scheduler: the CA that signed the cluster's
    certificates and this client's certificate and key (files), or, with none given, Dask's own
    configuration (``distributed.comm.tls.ca-file``, ``...tls.client.cert`` / ``.key``)."""
    distributed = import_distributed()
    given = [x for x in (ca_file, cert, key) if x is not None]
    if given:
        if len(given) != 3:
            raise ArmtwinError("a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key together")
        from armtwin.io import check_regular_file
        from pathlib import Path

        for what, f in (("--tls-ca-file", ca_file), ("--tls-cert", cert), ("--tls-key", key)):
            check_regular_file(Path(str(f)), what, 1 << 20)
        return distributed.Security(tls_ca_file=str(ca_file), tls_client_cert=str(cert), tls_client_key=str(key),
                                    require_encryption=True)
    sec = distributed.Security()
    tls = sec.get_tls_config_for_role("client")
    if not (tls.get("ca_file") and tls.get("cert")):
        raise ArmtwinError("a tls:// scheduler needs its CA and a client certificate: --tls-ca-file, --tls-cert and "
                           "--tls-key (or Dask's distributed.comm.tls configuration)")
    return sec


def _split(address: str) -> tuple[str, str, int]:
    scheme, rest = address.split("://", 1)
    host, port = rest.rsplit(":", 1)
    return scheme, host.strip("[]"), int(port)


def _shown(data: bytes) -> str:
    """A stranger's bytes as printable ASCII (anything else as ``\\xNN``)."""
    return "".join(chr(b) if 32 <= b < 127 and b != 92 else f"\\x{b:02x}" for b in data[:24])


def probe_scheduler(address: str, security=None, timeout: float = CONNECT_TIMEOUT) -> None:
    """Connect to ``address`` and wait for a Dask scheduler's greeting (it speaks first: the
    length of its handshake message, then the message), before ``distributed`` reads from it.
    One :class:`ArmtwinError` for: nothing listening, nothing answering within ``timeout`` s, a
    TLS handshake that fails, an HTTP server (a dashboard port), or bytes that are not Dask's
    (whose claimed length once made distributed allocate 3 EiB)."""
    import time

    scheme, host, port = _split(address)
    deadline = time.monotonic() + timeout
    while True:          # a scheduler started a moment ago refuses until it listens: try until the deadline
        try:
            sock = socket.create_connection((host, port), timeout=max(deadline - time.monotonic(), 0.001))
            break
        except socket.timeout:
            raise ArmtwinError(f"cannot reach the Dask scheduler at {address}: no connection within {timeout:g} s; "
                               "expected a running scheduler reachable from here") from None
        except ConnectionRefusedError as exc:
            if time.monotonic() + 0.1 < deadline:
                time.sleep(0.1)
                continue
            raise ArmtwinError(f"cannot reach the Dask scheduler at {address} within {timeout:g} s "
                               f"({exc.strerror or exc}); expected a running scheduler (dask scheduler --host HOST "
                               "--port PORT, and dask worker processes)") from None
        except OSError as exc:
            raise ArmtwinError(f"cannot reach the Dask scheduler at {address} ({exc.strerror or exc}); expected a "
                               "running scheduler (dask scheduler --host HOST --port PORT, and dask worker "
                               "processes)") from None
    try:
        if scheme == "tls":
            import ssl

            if security is None:
                raise ArmtwinError(f"{address}: a tls:// scheduler needs certificates; expected --tls-ca-file, "
                                   "--tls-cert and --tls-key")
            ctx = security.get_connection_args("client")["ssl_context"]
            try:
                sock = ctx.wrap_socket(sock, server_hostname=host)
            except (ssl.SSLError, OSError) as exc:
                why = getattr(exc, "reason", None) or exc.strerror or type(exc).__name__
                raise ArmtwinError(f"the Dask scheduler at {address} does not complete a TLS handshake with this "
                                   f"client's certificates ({why}); expected a scheduler started with TLS and the CA "
                                   "that signed its certificate (or a tcp:// address)") from None
        head = b""
        while len(head) < 8:
            sock.settimeout(max(deadline - time.monotonic(), 0.001))
            try:
                chunk = sock.recv(8 - len(head))
            except socket.timeout:
                chunk = None
            except OSError as exc:
                raise ArmtwinError(f"the Dask scheduler at {address} dropped the connection ({exc.strerror or exc}); "
                                   "expected a Dask scheduler") from None
            if chunk is None:
                raise ArmtwinError(_silent(sock, address, timeout, head)) from None
            if not chunk:
                raise ArmtwinError(f"{address} closed the connection without a Dask greeting; expected a Dask "
                                   "scheduler at that address") from None
            head += chunk
        (n,) = struct.unpack("<Q", head)
        if not 0 < n <= MAX_GREETING_BYTES:
            hint = (" (an HTTP server: is this the dashboard port rather than the scheduler's?)"
                    if head.startswith(b"HTTP/") else
                    " (TLS: address it as tls://)" if head[:1] in (b"\x15", b"\x16") and head[1:2] == b"\x03" else "")
            raise ArmtwinError(f"{address} answered, but not in Dask's protocol: it began with '{_shown(head)}'"
                               f"{hint}; expected a Dask scheduler")
    finally:
        try:
            sock.close()
        except OSError:
            pass


def _silent(sock, address: str, timeout: float, head: bytes) -> str:
    """Why nothing came: ask as an HTTP client once (a web server answers that)."""
    try:
        sock.settimeout(2.0)
        sock.sendall(b"HEAD / HTTP/1.0\r\n\r\n")
        reply = sock.recv(64)
    except OSError:
        reply = b""
    if reply.startswith(b"HTTP/"):
        return (f"{address} is an HTTP server ('{_shown(reply.splitlines()[0])}'), not a Dask scheduler; expected "
                "the scheduler's own port (8786 by default; 8787 is its dashboard)")
    if reply[:1] in (b"\x15", b"\x16"):
        return f"{address} speaks TLS; expected it addressed as tls://... with --tls-ca-file, --tls-cert and --tls-key"
    return (f"{address} accepted the connection but sent {'only part of a' if head else 'no'} Dask greeting within "
            f"{timeout:g} s; expected a Dask scheduler at that address (it greets at once; a TLS scheduler is "
            "addressed as tls://)")


def _within(seconds: float, fn, what: str):
    """``fn()`` in a helper thread, or an ArmtwinError after ``seconds`` (a call that never returns
    leaves its daemon thread behind; the command ends anyway)."""
    box: dict = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:      # handed to the caller's thread
            box["error"] = exc

    t = threading.Thread(target=run, name="dask-connect", daemon=True)
    t.start()
    t.join(seconds)
    if t.is_alive():
        raise ArmtwinError(f"{what} did not complete within {seconds:g} s; expected a Dask scheduler that answers")
    if "error" in box:
        raise box["error"]
    return box["value"]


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
                timeout: float = CONNECT_TIMEOUT, security=None) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler`` (an address, ``tcp://`` or ``tls://``, or a
    scheduler file) or on a new LocalCluster of ``workers`` processes (default: the cores).
    ``quiet`` silences distributed's own logging while the block runs (the command line does;
    its errors are one line); ``timeout``: seconds to reach the scheduler and hear its greeting
    (:func:`probe_scheduler`); ``security``: a ``distributed.Security`` (default for ``tls://``:
    :func:`tls_security` from Dask's configuration)."""
    if scheduler is not None and workers is not None:
        raise ArmtwinError("give either --workers (a cluster on this machine) or --scheduler (an existing one), not both")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ArmtwinError(f"--workers must be a whole number >= 1; got {workers!r}")
    address = scheduler_address(scheduler, timeout) if scheduler is not None else None
    distributed = import_distributed()
    if address is not None:
        if address.startswith("tls://") and security is None:
            security = tls_security()
        if security is not None and not address.startswith("tls://"):
            raise ArmtwinError(f"TLS certificates were given for {address}; expected a tls:// scheduler address")
        probe_scheduler(address, security, timeout)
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
                client = _within(timeout + 5.0, lambda: distributed.Client(address, timeout=timeout, security=security),
                                 f"connecting to the Dask scheduler at {address}")
        except ArmtwinError:
            _close(client, cluster)
            raise
        except (OSError, TimeoutError) as exc:
            _close(client, cluster)
            where = f"the Dask scheduler at {address}" if address else "a local Dask cluster"
            raise ArmtwinError(f"cannot reach {where} within {timeout:g} s ({str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__}); "
                               "expected a running scheduler (dask scheduler --host HOST --port PORT, and dask worker "
                               "processes)") from None
        except Exception as exc:          # bytes that were not Dask's after all, a refused TLS, ...
            _close(client, cluster)
            where = f"the Dask scheduler at {address}" if address else "a local Dask cluster"
            raise ArmtwinError(f"cannot use {where} ({type(exc).__name__}: {str(exc).splitlines()[0][:200] if str(exc) else ''}); "
                               "expected a Dask scheduler that this client may connect to") from None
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


def run_tasks(fn: Callable, tasks: Sequence, client: Any = None, *, progress: bool | None = None, desc: str = "fills",
              check: Callable | None = None, **kwargs) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(tasks[index], **kwargs))`` for every task: on ``client`` (submitted at
    once) in the order results arrive, or (``client`` None) one after another in this process.
    ``progress``: None shows a tqdm bar over all tasks on a TTY. ``check(task, result)`` (on a
    client) sees every result from a worker before it is yielded and raises ArmtwinError for one
    that is not what ``fn`` returns (a broken or lying worker). Errors: see the module docstring."""
    tasks = list(tasks)
    if client is None:
        return _serial(fn, tasks, progress, desc, kwargs)
    distributed = import_distributed()
    try:
        futures = client.map(_guarded, tasks, fn=fn, pure=False, retries=RETRIES, **kwargs)
    except (distributed.CancelledError, OSError) as exc:
        raise _lost(client, len(tasks), exc) from None
    results = _gather(futures, client, progress, desc)
    return results if check is None else _checked(results, tasks, check)


def _checked(results, tasks, check):
    for i, result in results:
        check(tasks[i], result)
        yield i, result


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
                raise ArmtwinError(str(result.message)[:2000] if isinstance(result.message, str) else
                                   "a Dask worker failed a task and sent back a message that is not text")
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
