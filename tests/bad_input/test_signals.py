"""Class 3 (signals): SIGTERM and SIGHUP do what Ctrl-C does in ``mirror``, ``measure`` and
``execute``: the arm is stopped (the firmware emulator sees BRAKE and no MOVE after it), the log
or measurement file is closed complete, and the exit status is 128 + the signal (143, 129).

The four runs go in parallel, each against its own firmware emulator on a pty."""

from __future__ import annotations

import csv
import io
import signal
import subprocess
import sys
import time

import numpy as np

from armtwin.bridge import FirmwareEmulator
from armtwin.bridge.log import sample_columns
from armtwin.urdf import load_robot

#: columns of a makeblock-rrp sample log (its joint names, the sample fields, the commands)
LOG_COLUMNS = len(sample_columns(load_robot("makeblock-rrp").family.joint_names))


def _complete_csv(path, columns: int) -> int:
    text = path.read_text()
    assert text.endswith("\n"), text[-200:]
    rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].startswith("#")]
    assert all(len(r) == columns for r in rows), rows[-1]
    return len(rows) - 1


def test_sigterm_and_sighup_stop_the_arm_and_close_the_files(tmp_path, child_env):
    path = tmp_path / "path.npz"
    np.savez(path, path_q=np.linspace([0.0, 0.0, 0.0], [1.2, 0.8, 0.0], 40), robot="makeblock-rrp")
    (tmp_path / "poses.csv").write_text("q1,q2,q3\n1.0,0.0,0.0\n-1.0,0.5,0.0\n1.0,-0.5,0.0\n")
    (tmp_path / "tcp.csv").write_text("0.1,0.1,0.0\n0.1,0.1,0.0\n0.1,0.1,0.0\n")
    mb = ["makeblock-rrp", "--backend", "makeblock", "--scene", "none"]
    runs = {
        "mirror-TERM": (signal.SIGTERM, ["mirror", *mb, "--quiet", "--duration", "60", "--log", "mirror1.csv"],
                        "mirror1.csv", LOG_COLUMNS),
        "mirror-HUP": (signal.SIGHUP, ["mirror", *mb, "--quiet", "--duration", "60", "--log", "mirror2.csv"],
                       "mirror2.csv", LOG_COLUMNS),
        "measure-TERM": (signal.SIGTERM, ["measure", *mb, "--poses", "poses.csv", "--tcp", "tcp.csv",
                                          "-o", "meas.csv"], "meas.csv", 7),
        "execute-TERM": (signal.SIGTERM, ["execute", str(path), "--backend", "makeblock", "--scene", "none",
                                          "--log", "exec.csv"], "exec.csv", LOG_COLUMNS),
    }
    emus, procs, at_signal = {}, {}, {}
    try:
        for name, (_, argv, _, _) in runs.items():
            # READY comes 2 s after the start, when the child has opened the port
            emus[name] = FirmwareEmulator(watchdog_ms=0, boot_delay_s=2.0).start()
            procs[name] = subprocess.Popen([sys.executable, "-m", "armtwin", *argv, "--port", emus[name].port],
                                           cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                           text=True, env=child_env)
        deadline = time.monotonic() + 40
        while len(at_signal) < len(runs) and time.monotonic() < deadline:
            for name, (sig, argv, _, _) in runs.items():
                verbs = [m.verb for m in list(emus[name].received)]
                busy = verbs.count("MOVE") >= 5 if argv[0] != "mirror" else verbs.count("READ") >= 30
                if name not in at_signal and busy:
                    at_signal[name] = len(verbs)
                    procs[name].send_signal(sig)
            time.sleep(0.02)
        results, hung = {}, []
        for name, p in procs.items():
            try:
                results[name] = p.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                hung.append(name)
                p.kill()
                results[name] = p.communicate()
    finally:
        for p in procs.values():
            p.kill()
        for e in emus.values():
            e.stop()
    assert set(at_signal) == set(runs), {n: results.get(n) for n in runs if n not in at_signal}
    assert not hung, {n: results[n] for n in hung}
    for name, (sig, argv, out_file, columns) in runs.items():
        proc, (_, err) = procs[name], results[name]
        assert proc.returncode == 128 + sig, (name, err)
        assert "terminated" in err and "Traceback" not in err, (name, err)
        tail = [m.verb for m in emus[name].received][at_signal[name]:]
        assert "BRAKE" in tail and "MOVE" not in tail[tail.index("BRAKE"):], (name, tail)
        rows = _complete_csv(tmp_path / out_file, columns)
        assert rows >= (0 if argv[0] == "measure" else 3), (name, rows)

