"""Measurement capture, the sample log and the hil CLI (mirror / measure / execute)."""
import csv
import io
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from armtwin.bridge import SafeArm, SampleLog, SimBackend, measure, sim_tcp_source, stream_tcp_source
from armtwin.bridge.measuring import prompt_tcp_source
from armtwin.cli import main
from armtwin.errors import ArmtwinError
from armtwin.urdf import load_robot

PS = load_robot("hebi-rrr")
POSES = np.array([[0.1, 0.2, 0.3], [0.5, 0.5, -0.5], [-0.5, 1.0, 0.5], [1.0, 0.3, 0.2]])


def test_measure_is_resumable_and_in_spec_format(make_twin, tmp_path):
    out = tmp_path / "meas.csv"
    twin = make_twin(PS, None)
    b = SimBackend(PS, realtime=False, tcp_noise=0.0005, seed=2)
    b.connect()
    arm = SafeArm(b, twin)
    r1 = measure(arm, POSES[:2], out, tcp_source=sim_tcp_source(b), settle_tol=0.002)
    before = out.read_text()
    r2 = measure(arm, POSES, out, tcp_source=sim_tcp_source(b), settle_tol=0.002)
    assert (r1["new"], r2["done"], r2["new"]) == (2, 2, 2)
    text = out.read_text()
    assert text.startswith(before)                                 # continued, never truncated
    rows = list(csv.DictReader(io.StringIO(text)))
    assert list(rows[0]) == ["joint1", "joint2", "joint3", "x", "y", "z", "t"] and len(rows) == 4
    q = np.array([[float(r[k]) for k in ("joint1", "joint2", "joint3")] for r in rows])
    xyz = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    assert np.allclose(q, POSES, atol=0.002)
    assert np.max(np.linalg.norm(xyz - PS.tcp(q), axis=1)) < 0.004    # true TCP + 0.5 mm noise
    from armtwin.identify import read_measurements
    assert read_measurements(str(out), PS.family).q.shape == (4, 3)
    b.close()


def test_tcp_sources(tmp_path):
    f = tmp_path / "tcp.txt"
    f.write_text("x,y,z\n0.1,0.2,0.3\n# comment\n\n0.4 0.5 0.6\n")
    src = stream_tcp_source(str(f), skip=1)
    assert np.allclose(src(None), [0.4, 0.5, 0.6])
    with pytest.raises(ArmtwinError, match="ended after"):
        src(None)
    answers = iter(["oops", "1, 2, 3"])
    typed = prompt_tcp_source(ask=lambda _: next(answers), out=io.StringIO())
    assert np.allclose(typed(np.zeros(3)), [1, 2, 3])


def test_measure_refuses_a_foreign_file(make_twin, tmp_path):
    out = tmp_path / "other.csv"
    out.write_text("a,b\n1,2\n")
    b = SimBackend(PS, realtime=False)
    b.connect()
    with pytest.raises(ArmtwinError, match="header"):
        measure(SafeArm(b, make_twin(PS, None)), POSES, out, tcp_source=sim_tcp_source(b))
    assert out.read_text() == "a,b\n1,2\n"
    b.close()


def test_log_counts_drops_when_the_queue_is_full(tmp_path):
    log = SampleLog(tmp_path / "x.jsonl", maxsize=2)
    log._f.write = _slow(log._f.write)                     # a slow disk
    results = [log.put({"i": i}) for i in range(200)]
    log.close()
    lines = (tmp_path / "x.jsonl").read_text().splitlines()
    assert log.dropped == results.count(False) > 0
    assert len(lines) == log.written == 200 - log.dropped


def _slow(write):
    def w(s):
        time.sleep(0.002)
        return write(s)
    return w


def test_cli_measure_and_execute(tmp_path, capsys):
    poses = tmp_path / "poses.csv"
    poses.write_text("q1,q2,q3\n" + "\n".join(",".join(map(str, p)) for p in POSES[:2]) + "\n")
    out = tmp_path / "m.csv"
    args = ["measure", "hebi-rrr", "--backend", "sim", "--fast", "--seed", "1", "--scene", "none",
            "-o", str(out), "--poses", str(poses), "--true-set", "l3=0.27"]
    assert main(args) == 0
    assert main(args) == 0 and "nothing to do" in capsys.readouterr().out
    rows = out.read_text().splitlines()
    assert len(rows) == 3
    x = [float(v) for v in rows[1].split(",")]
    assert np.allclose(x[3:6], PS.with_lengths({"l3": 0.27}).tcp(np.array(x[:3])), atol=0.005)

    pol = tmp_path / "p.npz"
    np.savez(pol, path_q=np.linspace([0, 0, 0], [0.6, 0.4, 0.3], 15), robot="hebi-rrr")
    assert main(["execute", str(pol), "--backend", "sim", "--fast", "--scene", "none", "--goal", "0.3", "0.2", "0.3",
                 "--log", str(tmp_path / "e.csv")]) == 0
    text = capsys.readouterr().out
    assert "measured TCP" in text and "distance to goal" in text
    assert len((tmp_path / "e.csv").read_text().splitlines()) > 10
    np.savez(pol, q=np.zeros(3))
    assert main(["execute", str(pol), "--backend", "sim"]) == 2
    assert "neither a policy nor a 'path_q'" in capsys.readouterr().err


def test_cli_makeblock_without_port(capsys):
    assert main(["mirror", "makeblock-rrp", "--backend", "makeblock", "--duration", "0.1"]) == 2
    assert "--port" in capsys.readouterr().err


def _sigint_as(disposition):
    return lambda: signal.signal(signal.SIGINT, disposition)


@pytest.mark.parametrize("inherited", [signal.SIG_DFL, signal.SIG_IGN], ids=["default", "ignored"])
def test_ctrl_c_during_mirroring_leaves_a_parseable_log(tmp_path, inherited):
    """Ctrl-C stops the arm and closes the log, also where the command came in with SIGINT
    ignored (a shell's ``&``, a CI runner's background child)."""
    log = tmp_path / "mirror.csv"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "armtwin", "mirror", "hebi-rrr", "--backend", "sim",
                             "--scene", "none", "--log", str(log), "--quiet", "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=_sigint_as(inherited))
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 2000):
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "arm stopped, log closed" in err
    text = log.read_text()
    assert text.endswith("\n")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) > 10
    seqs = [int(r["seq"]) for r in rows]
    from armtwin.bridge.log import sample_columns

    width = len(sample_columns(load_robot("hebi-rrr").family.joint_names))
    assert all(len(r) == width and None not in r.values() for r in rows)
    assert seqs == sorted(seqs) and all(np.isfinite(float(r["x"])) for r in rows)
