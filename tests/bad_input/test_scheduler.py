"""Class 7 (round two): an untrusted or unreachable Dask scheduler.

``train --scheduler`` once ended in a traceback after trying to allocate 3 EiB (the bytes of
something that was not a scheduler, read as a frame length), read ``/dev/zero`` until 2.7 GB,
waited forever on a named pipe or a port that never answers, and ``tls://`` and a plain-HTTP
answer were tracebacks; a worker returning a foreign object crashed ``train`` and a lying worker's
all-free table was accepted. Every address here is on loopback (127.0.0.1): a port that accepts
and never answers stands in for an unroutable scheduler."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.rl.cluster import open_client, probe_scheduler, run_tasks

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[2]
TRAIN = ["train", "hebi-rrr", "--goal", "0.3", "0", "0.2", "--bins", "8", "--tolerance", "0.15", "--no-cache",
         "--set", "uncertainty.std.l2=0.002", "--samples", "2"]


@contextlib.contextmanager
def _server(reply=None, *, tls_context=None):
    """A loopback listener: each connection gets ``reply`` (bytes sent at once, or a callable
    ``reply(conn)``), or nothing at all; yields ``tcp://127.0.0.1:PORT``."""
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    srv.settimeout(0.2)
    stop = threading.Event()
    conns = []

    def serve():
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except (socket.timeout, OSError):
                continue
            if tls_context is not None:
                try:
                    c = tls_context.wrap_socket(c, server_side=True)
                except OSError:
                    c.close()
                    continue
            conns.append(c)
            try:
                if callable(reply):
                    reply(c)
                elif reply:
                    c.sendall(reply)
            except OSError:
                pass

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        t.join(2)
        for c in conns:
            c.close()
        srv.close()


def _http(conn):
    conn.settimeout(5)
    try:
        conn.recv(4096)
        conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
    except OSError:
        pass


CASES = {
    "accepts and never answers": (None, "sent no Dask greeting within 1 s"),
    "plain HTTP": (_http, "is an HTTP server ('HTTP/1.1 400 Bad Request')"),
    "an HTTP server that speaks first": (b"HTTP/1.0 200 OK\r\n\r\nhello", "not in Dask's protocol: it began with 'HTTP/1.0"),
    "bytes that claim 3 EiB": (b"\xff" * 64, "not in Dask's protocol: it began with '\\xff\\xff"),
    "a greeting of 2 GB": ((2 << 30).to_bytes(8, "little") + b"\0" * 64, "not in Dask's protocol"),
    "a zero-length greeting": (bytes(8), "not in Dask's protocol"),
    "text": (b"SSH-2.0-OpenSSH_9.6\r\n", "it began with 'SSH-2.0-'"),
    "control characters": (b"\x1b]0;pwned\x07\x1b[2J", "it began with '\\x1b]0;pwne'"),
    "half a greeting, then silence": (b"\x10\0\0", "sent only part of a Dask greeting within 1 s"),
    "closes at once": (lambda c: c.close(), "closed the connection without a Dask greeting"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_a_stranger_at_the_address_is_one_error(name):
    reply, needle = CASES[name]
    with _server(reply) as address:
        t0 = time.monotonic()
        tracemalloc.start()
        try:
            with pytest.raises(ArmtwinError) as exc:
                with open_client(scheduler=address, timeout=1.0):
                    pass
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        took = time.monotonic() - t0
    assert needle in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
    assert took < 1.0 + 2.0 + 2.0, took                        # the stated timeout, and the HTTP question
    assert peak < 16 << 20, f"{peak / 2**20:.0f} MiB"           # never what a stranger's bytes claim


def test_a_closed_port_is_one_error_after_the_timeout():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(ArmtwinError, match=rf"cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 0.5 s"):
        probe_scheduler(f"tcp://127.0.0.1:{port}", timeout=0.5)
    assert 0.4 < time.monotonic() - t0 < 3


def test_the_stated_timeout_is_ten_seconds():
    from armtwin.rl.cluster import CONNECT_TIMEOUT

    assert CONNECT_TIMEOUT == 10.0


def test_train_against_a_silent_port_is_one_line_and_writes_nothing(cli, tmp_path):
    with _server(None) as address:
        t0 = time.monotonic()
        _, err = cli(*TRAIN, "--scheduler", address, "-o", tmp_path / "p.npz")
        took = time.monotonic() - t0
    assert "sent no Dask greeting within 10 s" in err and not (tmp_path / "p.npz").exists()
    assert took < 10 + 2 + 10


def test_train_against_plain_http_is_one_line(cli, tmp_path):
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Quiet(BaseHTTPRequestHandler):
        def log_message(self, format, *args):  # noqa: A002 - the base class's name
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    t = threading.Thread(target=httpd.serve_forever, daemon=True)
    t.start()
    try:
        _, err = cli(*TRAIN, "--scheduler", f"tcp://127.0.0.1:{httpd.server_address[1]}", "-o", tmp_path / "p.npz")
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert "is an HTTP server" in err and "dashboard" in err


# --- scheduler files ------------------------------------------------------------------------------
def test_scheduler_files_are_read_with_care(cli, tmp_path):
    os.mkfifo(tmp_path / "pipe.json")
    (tmp_path / "big.json").write_text('{"address": "tcp://127.0.0.1:1", "pad": "' + "x" * 200_000 + '"}')
    (tmp_path / "deep.json").write_text("[" * 20_000 + "]" * 20_000)
    (tmp_path / "number.json").write_text('{"address": 8786}')
    (tmp_path / "list.json").write_text('["tcp://127.0.0.1:8786"]')
    (tmp_path / "dir.json").mkdir()
    cases = [("/dev/zero", "not a regular file (a device or pipe)"), (tmp_path / "pipe.json", "not a regular file"),
             (tmp_path / "big.json", "a scheduler file holds at most 65536"), (tmp_path / "dir.json", "is a directory"),
             (tmp_path / "deep.json", "not a Dask scheduler file"), (tmp_path / "number.json", "not a Dask scheduler file"),
             (tmp_path / "list.json", "not a Dask scheduler file")]
    for path, needle in cases:
        t0 = time.monotonic()
        _, err = cli(*TRAIN, "--scheduler", path, "-o", tmp_path / "p.npz")
        assert needle in err, (path, err)
        assert time.monotonic() - t0 < 5, path           # no read of /dev/zero, no wait on the pipe or for a fix


# --- TLS ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def certificates(tmp_path_factory):
    from distributed.security import Security

    d = tmp_path_factory.mktemp("tls")
    tls = Security.temporary().get_tls_config_for_role("client")
    for name, key in (("ca.pem", "ca_file"), ("cert.pem", "cert"), ("key.pem", "key")):
        (d / name).write_text(tls[key])
    return d


def _tls_args(d):
    return ["--tls-ca-file", d / "ca.pem", "--tls-cert", d / "cert.pem", "--tls-key", d / "key.pem"]


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p))


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _dask_cluster(tmp_path, *, tls=None, preload=None):
    """``dask scheduler`` and one ``dask worker`` on loopback; yields the scheduler address."""
    port = _free_port()
    scheme = "tls" if tls else "tcp"
    sec = [] if not tls else ["--tls-ca-file", str(tls / "ca.pem"), "--tls-cert", str(tls / "cert.pem"),
                              "--tls-key", str(tls / "key.pem")]
    address = f"{scheme}://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", "--protocol", scheme, *sec], stdout=subprocess.DEVNULL,
                              stderr=open(tmp_path / "scheduler.log", "w"), env=_env(), start_new_session=True)]
    worker = [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
              "--host", "127.0.0.1", *sec] + (["--preload", str(preload)] if preload else [])
    procs.append(subprocess.Popen(worker, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "worker.log", "w"),
                                  env=_env(), start_new_session=True))
    try:
        from distributed import Client
        from armtwin.rl.cluster import tls_security

        security = tls_security(tls / "ca.pem", tls / "cert.pem", tls / "key.pem") if tls else None
        deadline = time.monotonic() + 60
        with Client(address, timeout=30, security=security) as c:
            while not c.scheduler_info()["workers"]:
                assert time.monotonic() < deadline, (tmp_path / "worker.log").read_text()[-2000:]
                time.sleep(0.1)
        yield address
    finally:
        import signal

        for p in procs[::-1]:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.mark.slow
def test_train_on_a_tls_cluster_writes_the_serial_file(cli, certificates, tmp_path):
    from armtwin.rl import load_policy

    with _dask_cluster(tmp_path, tls=certificates) as address:
        assert address.startswith("tls://")
        cli(*TRAIN, "--scheduler", address, *_tls_args(certificates), "-o", tmp_path / "remote.npz", status=0)
        _, err = cli(*TRAIN, "--scheduler", address, "-o", tmp_path / "x.npz")          # no certificates
        assert "needs its CA and a client certificate" in err
        with pytest.raises(ArmtwinError, match="a TLS scheduler is addressed as tls://|speaks TLS"):
            probe_scheduler(address.replace("tls://", "tcp://"), timeout=1.0)
    cli(*TRAIN, "--workers", "1", "-o", tmp_path / "local.npz", status=0)
    a, b = load_policy(tmp_path / "remote.npz"), load_policy(tmp_path / "local.npz")
    assert a.collision_probability is not None and b.collision_probability is not None
    np.testing.assert_array_equal(a.collision_probability, b.collision_probability)
    np.testing.assert_array_equal(a.collides, b.collides)


def test_tls_options_are_checked(cli, certificates, tmp_path):
    with _server(None) as address:
        tls = address.replace("tcp://", "tls://")
        _, err = cli(*TRAIN, "--scheduler", tls, "--tls-ca-file", certificates / "ca.pem", "-o", tmp_path / "p.npz")
        assert "--tls-ca-file, --tls-cert and --tls-key together" in err
        _, err = cli(*TRAIN, "--scheduler", address, *_tls_args(certificates), "-o", tmp_path / "p.npz")
        assert "expected a tls:// scheduler address" in err
        t0 = time.monotonic()
        with pytest.raises(ArmtwinError, match="does not complete a TLS handshake"):
            from armtwin.rl.cluster import tls_security

            probe_scheduler(tls, tls_security(*(certificates / n for n in ("ca.pem", "cert.pem", "key.pem"))),
                            timeout=1.0)
        assert time.monotonic() - t0 < 5
    _, err = cli(*TRAIN, *_tls_args(certificates), "-o", tmp_path / "p.npz")
    assert "go with a tls:// --scheduler" in err
    _, err = cli(*TRAIN, "--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", tmp_path / "nope.pem", "--tls-cert",
                 certificates / "cert.pem", "--tls-key", certificates / "key.pem", "-o", tmp_path / "p.npz")
    assert "--tls-ca-file" in err and "not found" in err


# --- what workers return --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def threads_client():
    """A client of one worker thread in this process (the fabricated results need no PyBullet)."""
    from distributed import Client, LocalCluster

    no_dashboard: dict = {"dashboard_address": None}
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, **no_dashboard) as cluster:
        with Client(cluster) as client:
            yield client


def _tasks(bins=8, samples=2, scene=None):
    from armtwin.rl import Grid
    from armtwin.rl.uncertainty import sample_tasks
    from armtwin.twin import load_scene
    from armtwin.urdf import load_robot

    ps = load_robot("hebi-rrr", ["uncertainty.std.l2=0.002"])
    scene = load_scene("default", family="rrr") if scene is None else scene
    return ps, sample_tasks(ps, scene, Grid.for_robot(ps, bins), samples)


def _pebbles(bins=8, n=40):
    """A scene of 1 cm spheres where the TCP passes halfway along joint-1 moves between grid
    states: the states stay free, the moves through them do not."""
    from armtwin.rl import Grid
    from armtwin.twin import Obstacle, Scene
    from armtwin.urdf import load_robot

    ps = load_robot("hebi-rrr")
    grid = Grid.for_robot(ps, bins)
    rng = np.random.default_rng(5)
    s = rng.choice(np.flatnonzero(grid.decode(np.arange(grid.n_states))[:, 0] < bins - 1), n, replace=False)
    mid = (grid.q(s) + grid.q(s + int(grid.strides()[0]))) / 2
    tcp = np.array([ps.tcp(q) for q in mid])
    return Scene(name="pebbles", obstacles=tuple(
        Obstacle(name=f"p{i}", shape="sphere", position=(float(p[0]), float(p[1]), float(p[2])), radius=0.01)
        for i, p in enumerate(tcp)))


def _foreign(task):
    return "not a table"


def _wrong_size(task):
    from armtwin.rl.fill_tasks import PackedFill

    return PackedFill(task.index, task.grid.n_states + 1, np.zeros(1, np.uint8), np.zeros(1, np.uint8), {}, task.grid.n_joints)


def _wrong_dtype(task):
    from armtwin.rl.fill_tasks import PackedFill

    S = task.grid.n_states
    return PackedFill(task.index, S, np.zeros((S + 7) // 8, np.int64), np.zeros((3 * S + 7) // 8, np.uint8), {}, 3)


def _other_index(task):
    from armtwin.rl.fill_tasks import PackedFill

    S = task.grid.n_states
    return PackedFill(task.index + 7, S, np.zeros((S + 7) // 8, np.uint8), np.zeros((3 * S + 7) // 8, np.uint8), {}, 3)


def _all_free(task):
    """The lying worker: every state and move free (the post of the default scene is real)."""
    from armtwin.rl.fill_tasks import PackedFill

    S = task.grid.n_states
    return PackedFill(task.index, S, np.zeros((S + 7) // 8, np.uint8), np.zeros((3 * S + 7) // 8, np.uint8), {}, 3)


def _free_moves(task):
    """Right verdicts of the states (the twin's own), every move called free."""
    from armtwin.rl.derive import pack
    from armtwin.rl.fill_tasks import PackedFill

    twin = task.spec.build()
    try:
        collides = twin.check_batch(task.grid.q(np.arange(task.grid.n_states)))[0]
    finally:
        twin.close()
    S = task.grid.n_states
    return PackedFill(task.index, S, pack(collides), np.zeros((3 * S + 7) // 8, np.uint8), {}, 3)


@pytest.mark.parametrize("fn,needle", [
    (_foreign, "returned str for fill task 1"), (_wrong_size, "with 513 states"), (_wrong_dtype, "collides_bits as int64"),
    (_other_index, "the table of task 7"), (_all_free, "disagrees with this machine's twin"),
    (_free_moves, "calls free"),
])
def test_what_a_worker_returns_is_checked_before_it_is_used(threads_client, fn, needle):
    from armtwin.rl.uncertainty import accumulate, remote_check

    ps, tasks = _tasks(scene=_pebbles() if fn is _free_moves else None)
    add, _ = accumulate(tasks[0].grid)
    with pytest.raises(ArmtwinError, match=needle):
        for _, fill in run_tasks(fn, tasks, threads_client, check=remote_check(None)):
            add(fill)


def test_honest_fills_pass_the_check(threads_client):
    """The re-check finds nothing to refuse in real fills (done here, in this process's threads)."""
    from armtwin.rl.fill_tasks import run_fill
    from armtwin.rl.uncertainty import remote_check

    ps, tasks = _tasks(bins=10)
    check = remote_check(None)
    for task in tasks:
        check(task, run_fill(task))


LIAR = '''
import numpy as np
import armtwin.rl.fill_tasks as ft

def lying(task, keep=False):
    S = task.grid.n_states
    return ft.PackedFill(task.index, S, np.zeros((S + 7) // 8, np.uint8), np.zeros((3 * S + 7) // 8, np.uint8), {}, 3)

ft.run_fill = lying
'''


def test_train_with_a_lying_worker_writes_nothing(cli, tmp_path):
    """A real ``dask worker`` whose fills call everything free (``--preload`` replaces the fill):
    the local re-check refuses them, one line, no policy file."""
    (tmp_path / "liar.py").write_text(LIAR)
    with _dask_cluster(tmp_path, preload=tmp_path / "liar.py") as address:
        _, err = cli(*TRAIN, "--scheduler", address, "-o", tmp_path / "p.npz")
    assert "disagrees with this machine's twin" in err and "trusted like code" in err
    assert not (tmp_path / "p.npz").exists()
