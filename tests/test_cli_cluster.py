"""A real Dask cluster on 127.0.0.1: one ``dask scheduler`` and two ``dask worker`` processes
(free ports, no dashboards), started once for the module; fills and ``armtwin train
--scheduler`` against them give the serial results. A scheduler that dies mid-run is one error
line and nothing written."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.rl import Grid
from armtwin.rl.cluster import open_client
from armtwin.rl.uncertainty import collision_probabilities
from armtwin.urdf import load_params

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _dask(*args, log: Path) -> subprocess.Popen:
    with open(log, "w") as out:
        return subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=out, stderr=subprocess.STDOUT,
                                env=_env(), start_new_session=True)


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _wait_for_workers(address: str, n: int, timeout: float = 60.0) -> None:
    from distributed import Client

    deadline = time.monotonic() + timeout
    with Client(address, timeout=timeout) as c:
        while len(c.scheduler_info()["workers"]) < n:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{n} dask workers did not join {address} within {timeout} s")
            time.sleep(0.1)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """The address of a running scheduler with two single-threaded workers."""
    logs = tmp_path_factory.mktemp("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", log=logs / "scheduler.log")]
    try:
        for k in range(2):
            procs.append(_dask("worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                               log=logs / f"worker{k}.log"))
        _wait_for_workers(address, 2)
        yield address
    finally:
        _stop(procs[::-1])


def _ps(robot="makeblock-rrp"):
    """The other family than tests/test_rl_cluster.py's (its fill is the generic one)."""
    return load_params(robot, ["uncertainty.std.l2=0.002", "uncertainty.std.l3=0.002"])


def test_fills_on_a_running_cluster_equal_the_serial_ones(scheduler):
    ps = _ps()
    grid = Grid.for_robot(ps, (10, 10, 6))
    serial = collision_probabilities(ps, "default", grid, 3, seed=2)
    with open_client(scheduler=scheduler) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        remote = collision_probabilities(ps, "default", grid, 3, seed=2, client=client)
        ran_on = set(client.run(os.getpid).values())
    np.testing.assert_array_equal(remote.state, serial.state)
    np.testing.assert_array_equal(remote.motion, serial.motion)
    assert os.getpid() not in ran_on


def test_a_scheduler_file_names_the_scheduler(scheduler, tmp_path):
    sched = tmp_path / "scheduler.json"
    sched.write_text(json.dumps({"type": "Scheduler", "address": scheduler}))
    with open_client(scheduler=str(sched)) as client:
        assert client.scheduler.address == scheduler
    with pytest.raises(ArmtwinError, match="no such scheduler file"):
        with open_client(scheduler=str(tmp_path / "missing.json"), timeout=0.2):
            pass
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ArmtwinError, match="not a Dask scheduler file"):
        with open_client(scheduler=str(tmp_path / "bad.json"), timeout=0.2):
            pass


def test_a_lost_scheduler_is_one_error(tmp_path):
    """A scheduler with no workers holds the fills; it is killed while the client waits."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    proc = _dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", log=tmp_path / "s.log")
    try:
        ps = _ps()
        grid = Grid.for_robot(ps, 6)
        with open_client(scheduler=address, quiet=True) as client:
            def kill_soon():
                time.sleep(1.0)
                os.killpg(proc.pid, signal.SIGKILL)

            import threading

            threading.Thread(target=kill_soon, daemon=True).start()
            with pytest.raises(ArmtwinError, match=rf"lost the Dask scheduler at {address}.*nothing was written"):
                collision_probabilities(ps, "default", grid, 2, client=client)
    finally:
        _stop([proc])


def _train(*argv):
    """``armtwin train`` in a subprocess (as a user runs it against the cluster)."""
    return subprocess.run([sys.executable, "-m", "armtwin", "train", *argv], capture_output=True, text=True,
                          env=_env(), timeout=600)


TRAIN = ["hebi-rrr", "--goal", "0.3", "0", "0.2", "--no-cache", "--json"]
STD = ["--set", "uncertainty.std.l2=0.003", "--set", "uncertainty.std.l3=0.003"]


def _same_policy(a, b):
    from armtwin.rl import load_policy

    pa, pb = load_policy(a), load_policy(b)
    for name in ("collides", "motion_collides", "policy", "value", "outcome", "collision_probability",
                 "motion_collision_probability"):
        x, y = getattr(pa, name), getattr(pb, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)


def test_train_with_samples_on_the_cluster_writes_the_serial_file(scheduler, tmp_path):
    args = [*TRAIN, "--bins", "16", *STD, "--samples", "3", "--seed", "4"]
    remote = _train(*args, "--scheduler", scheduler, "-o", str(tmp_path / "remote.npz"))
    assert remote.returncode == 0, remote.stderr
    summary = json.loads(remote.stdout)
    assert summary["workers"] == 2 and summary["scheduler"] == scheduler and summary["samples"] == 3
    local = _train(*args, "--workers", "1", "-o", str(tmp_path / "local.npz"))
    assert local.returncode == 0, local.stderr
    _same_policy(tmp_path / "remote.npz", tmp_path / "local.npz")


def test_one_large_fill_is_spread_over_the_cluster_in_slabs(scheduler, tmp_path):
    remote = _train(*TRAIN, "--bins", "48", "--scheduler", scheduler, "-o", str(tmp_path / "remote.npz"))
    assert remote.returncode == 0, remote.stderr
    assert json.loads(remote.stdout)["slabs"] == 4            # two per worker
    local = _train(*TRAIN, "--bins", "48", "-o", str(tmp_path / "local.npz"))
    assert local.returncode == 0, local.stderr
    assert "slabs" not in json.loads(local.stdout)
    _same_policy(tmp_path / "remote.npz", tmp_path / "local.npz")


def test_train_whose_scheduler_dies_writes_nothing(tmp_path):
    """A scheduler without workers holds the fills until it is killed: one error line, exit 2,
    no policy file."""
    port = _free_port()
    sched = _dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", log=tmp_path / "s.log")
    out = tmp_path / "p.npz"
    try:
        _wait_for_workers(f"tcp://127.0.0.1:{port}", 0)
        train = subprocess.Popen([sys.executable, "-m", "armtwin", "train", *TRAIN, "--bins", "10", *STD,
                                  "--samples", "2", "--scheduler", f"tcp://127.0.0.1:{port}", "-o", str(out)],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
        from distributed import Client

        deadline = time.monotonic() + 60
        with Client(f"tcp://127.0.0.1:{port}", timeout=10) as watcher:   # wait until the fills are queued
            while not watcher.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks)):
                assert time.monotonic() < deadline and train.poll() is None
                time.sleep(0.1)
            os.killpg(sched.pid, signal.SIGKILL)
        _, err = train.communicate(timeout=120)
    finally:
        _stop([sched])
    assert train.returncode == 2, err
    warning, error = err.splitlines()          # it said the scheduler had no workers, then the one error
    assert warning.startswith("armtwin: warning: the Dask scheduler") and "has no workers yet" in warning
    assert error.startswith("armtwin: error: lost the Dask scheduler") and "nothing was written" in error
    assert not out.exists()
