"""Hardware-free trials of the bridge, as a user runs them: ``armtwin emulate makeblock`` on a
pseudo-terminal (the port first, faults on request, SIGTERM ends it), execute on the Makeblock
linear axis through the shipped lead-screw mapping, and a mirrored simulated arm that moves."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.urdf import load_robot


def _start_emulator(*args):
    proc = subprocess.Popen([sys.executable, "-m", "armtwin", "emulate", "makeblock", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    port = proc.stdout.readline().strip()
    return proc, port


def test_emulate_prints_its_port_first_and_stops_on_sigterm():
    from armtwin.bridge import BridgeFault, SerialGripper

    proc, port = _start_emulator("--gripper", "--fault", "reboot", "--after", "1.0")
    try:
        assert port.startswith("/dev/")
        with SerialGripper(port, timeout_s=0.1, ready_timeout_s=1.0) as g:
            assert g.close_grip() == "CLOSED" and g.state() == "CLOSED"
            time.sleep(1.3)                        # the injected reboot prints READY again
            with pytest.raises(BridgeFault) as exc:
                g.state()
            assert exc.value.kind == "rehome"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
        assert proc.stderr is not None
        err = proc.stderr.read()
        assert "fault injected: reboot" in err and "emulator stopped" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_emulate_hands_its_port_over_in_a_port_file(tmp_path):
    """``--port-file F``: F appears whole once the board answers (a script waits for it instead of
    sleeping), a second emulator refuses the same F, and F is gone when the emulator stops."""
    from armtwin.bridge import SerialGripper

    port_file = tmp_path / "board.port"
    proc, port = _start_emulator("--gripper", "--port-file", str(port_file))
    try:
        deadline = time.monotonic() + 60
        while not port_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert port_file.read_text() == port + "\n"
        with SerialGripper(port_file.read_text().strip(), timeout_s=0.2, ready_timeout_s=2.0) as g:
            assert g.open_grip() == "OPEN"
        again = subprocess.run([sys.executable, "-m", "armtwin", "emulate", "makeblock", "--port-file",
                                str(port_file)], capture_output=True, text=True, timeout=30)
        assert again.returncode == 2 and "exists" in again.stderr and "--force" in again.stderr
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
        assert not port_file.exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_emulate_rejects_a_bad_fault_time():
    proc = subprocess.run([sys.executable, "-m", "armtwin", "emulate", "makeblock", "--fault", "silent", "--after",
                           "-1"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and proc.stderr.startswith("armtwin: error: argument --after: expected")


def test_execute_drives_the_makeblock_linear_axis_through_the_lead_screw(tmp_path, capsys):
    """The shipped mapping turns the servo 0.0012732 m per radian: a 12 mm stroke is 540 degrees
    on the servo, tracked within the set's per-joint tolerance (it used to abort: 17 mm per
    reported degree against a 3.5 mm tolerance)."""
    from armtwin.bridge import FirmwareEmulator

    path = tmp_path / "path.npz"
    np.savez(path, path_q=np.array([[0.0, 0.0, 0.0], [0.2, 0.3, -0.006], [0.3, 0.4, -0.012]]), robot="makeblock-rrp")
    emu = FirmwareEmulator(watchdog_ms=500).start()
    try:
        code = main(["execute", str(path), "--backend", "makeblock", "--port", emu.port, "--scene", "none",
                     "--settle-tol", "0.01"])
        out = capsys.readouterr().out
        servo_deg = list(emu.angles)
    finally:
        emu.stop()
    assert code == 0, out
    assert servo_deg[2] == pytest.approx(np.degrees(-0.012 / 0.0012732395447351628), abs=1.0)   # ~ -540 deg
    track = [float(v) for v in out.split("tracking error max (")[1].split(")")[0].split(",")]
    assert track[2] < 0.002


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_mirroring_the_simulated_arm_shows_a_collision_free_sweep(robot, tmp_path, capsys):
    log = tmp_path / "m.csv"
    assert main(["mirror", robot, "--backend", "sim", "--fast", "--duration", "8", "--log", str(log), "--quiet"]) == 0
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    names = load_robot(robot).joint_names
    q = np.array([[float(r[n]) for n in names] for r in rows])
    assert len(rows) > 700
    assert np.ptp(q[:, 0]) > 0.3                       # joint 1 swings
    assert not any(r["collision"] in ("1", "True", "true") for r in rows)
    log = tmp_path / "still.csv"
    assert main(["mirror", robot, "--backend", "sim", "--fast", "--duration", "1", "--log", str(log), "--quiet",
                 "--motion", "none"]) == 0
    with open(log, newline="") as f:
        still = np.array([[float(r[n]) for n in names] for r in csv.DictReader(f)])
    assert np.ptp(still, axis=0).max() < 1e-9


def test_measure_on_the_makeblock_board_settles_at_whole_servo_degrees(tmp_path, capsys):
    """The servos move to and report whole degrees: a pose between two degrees is reached to
    within half a degree (8.7 mrad), more than measure's default 5 mrad settling tolerance. The
    safety layer settles a joint no closer than its device's step allows (it used to time out:
    'did not reach ... within 35 s')."""
    from armtwin.bridge import FirmwareEmulator
    from armtwin.urdf import load_robot

    ps = load_robot("makeblock-rrp")
    pose = np.array([np.radians(8.45), np.radians(-9.45), -0.002])      # 0.45 degree from a whole one
    poses, tcp = tmp_path / "poses.csv", tmp_path / "tcp.csv"
    poses.write_text("q1,q2,q3\n" + ",".join(repr(float(v)) for v in pose) + "\n")
    tcp.write_text(",".join(repr(float(v)) for v in ps.family.fk(pose, ps.p)) + "\n")
    out = tmp_path / "meas.csv"
    emu = FirmwareEmulator(watchdog_ms=500).start()
    try:
        code = main(["measure", "makeblock-rrp", "--backend", "makeblock", "--port", emu.port, "--poses", str(poses),
                     "--tcp", str(tcp), "-o", str(out)])
    finally:
        emu.stop()
    assert code == 0, capsys.readouterr().err
    with open(out, newline="") as f:
        rows = [r for r in csv.DictReader(f)]
    got = np.array([float(rows[0][k]) for k in ("joint1", "joint2", "joint3")])
    assert len(rows) == 1
    assert np.all(np.abs(got[:2] - pose[:2]) <= np.radians(0.5) + 1e-9)      # the whole degree next to the pose
    assert np.abs(np.degrees(got[:2]) - np.round(np.degrees(got[:2]))).max() < 1e-6


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"),
                    reason="hebi-py ships x86-64 wheels only (the hebi extra's marker)")
def test_the_hebi_path_runs_without_modules_on_the_imitation_group(tmp_path, capsys):
    """``--backend hebi --imitation``: every HEBI command on hebi-py's own offline group (its
    joints follow the commands), the gripper on an emulated serial board, as a user without
    modules tries them: mirror logs valid feedback, measure reaches its poses, pick-place
    closes and opens the gripper at the pick and place points."""
    import json

    from armtwin.bridge import FirmwareEmulator
    from armtwin.urdf import load_robot

    hebi = ["--backend", "hebi", "--imitation"]
    log = tmp_path / "m.csv"
    assert main(["mirror", "hebi-rrr", *hebi, "--duration", "0.5", "--log", str(log), "--quiet"]) == 0
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) > 30 and all(r["valid"] in ("1", "True", "true") for r in rows)

    ps = load_robot("hebi-rrr")
    poses = np.array([[0.2, 0.4, -0.5], [-0.3, 0.6, -0.9]])
    (tmp_path / "poses.csv").write_text("q1,q2,q3\n" + "\n".join(",".join(map(repr, map(float, p.tolist()))) for p in poses) + "\n")
    (tmp_path / "tcp.csv").write_text("\n".join(",".join(map(repr, map(float, ps.tcp(p).tolist()))) for p in poses) + "\n")
    meas = tmp_path / "meas.csv"
    assert main(["measure", "hebi-rrr", *hebi, "--poses", str(tmp_path / "poses.csv"),
                 "--tcp", str(tmp_path / "tcp.csv"), "-o", str(meas)]) == 0, capsys.readouterr().err
    got = np.loadtxt(meas, delimiter=",", comments="#", skiprows=1, usecols=(0, 1, 2), ndmin=2)
    np.testing.assert_allclose(got, poses, atol=0.006)
    capsys.readouterr()

    emu = FirmwareEmulator(gripper=True, watchdog_ms=0).start()
    try:
        code = main(["pick-place", "hebi-rrr", "--pick", "0.3", "-0.1", "0.1", "--place", "0.15", "0.3", "0.15",
                     *hebi, "--gripper-port", emu.port, "--json"])
    finally:
        emu.stop()
    out = capsys.readouterr().out
    assert code == 0, out
    r = json.loads(out)
    assert r["ok"] and [e["action"] for e in r["gripper"]] == ["close", "open"]
    assert r["pick_error_m"] < 0.002 and r["place_error_m"] < 0.002


def test_imitation_is_for_the_hebi_backend_only(capsys):
    assert main(["mirror", "hebi-rrr", "--backend", "sim", "--imitation", "--duration", "0.1"]) == 2
    assert "--imitation only applies to --backend hebi" in capsys.readouterr().err
