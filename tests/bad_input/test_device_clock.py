"""Class 1 (round two): a device's claimed age never extends the staleness deadline.

A Makeblock READ reply once claimed an age of -100 s and the board then went silent: the host kept
sending MOVE for 3.0 s and braked at 3.6 s (documented: within 0.26 s); with -1.5 s it braked at
1.77 s and said "no valid feedback for 251 ms". Staleness is measured on the host's clock from the
last valid sample; a negative, future, non-finite or implausible age or timestamp is a ``clock``
fault at once. Every command that moves an arm is run against lying boards (the firmware emulator's
``lie_age`` knob, ``armtwin emulate --fault age``), counting the commands sent after the lie."""

from __future__ import annotations

import csv
import io
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from armtwin.bridge import BridgeFault, FirmwareEmulator, MakeblockBackend, SafeArm, SimBackend, mirror
from armtwin.urdf import load_robot

MB = load_robot("makeblock-rrp")
PS = load_robot("hebi-rrr")
RATE_HZ = 20.0
SLACK_S = 0.05          # a thread wake-up on a loaded 2-core machine

#: (what the board reports as the angles' age, then) -> every one is a clock fault at once
LIES = {
    "100 s in the future": -100000,
    "1.5 s in the future": -1500,
    "1 ms in the future": -1,
    "not a number": "nan",
    "infinite": "inf",
    "text": "soon",
    "older than the request": 300,
    "a wrapped unsigned clock": "4294967290",
    "a billion ms": 1e9,
}


def _lie_after(emu, lie, *, verb="MOVE", count=5, then: str | None = "silent", replies: int | None = 1):
    """Once the host has sent ``count`` commands ``verb`` (the arm moves), READ replies lie
    (``replies`` of them), then the board does ``then``."""

    def inject():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sum(m.verb == verb for m in list(emu.received)) < count:
            time.sleep(0.005)
        with emu.lock:
            emu.lie_age, emu.lie_replies, emu.after_lies = lie, replies, then

    threading.Thread(target=inject, daemon=True).start()


def _after_lie(emu) -> list[str]:
    assert emu.lies_sent, "no lying reply was sent"
    return [m.verb for m in list(emu.received)[emu.lies_sent[0]:]]


@pytest.mark.parametrize("lie", list(LIES.values()), ids=list(LIES))
@pytest.mark.parametrize("then", ["silent", None])
def test_a_lying_age_stops_the_arm_at_once(make_twin, lie, then):
    emu = FirmwareEmulator(watchdog_ms=0).start()
    backend = MakeblockBackend(MB, emu.port, timeout_s=0.1, ready_timeout_s=1.0, reconnect_attempts=1,
                               reconnect_delay_s=0.05)
    try:
        with backend:
            arm = SafeArm(backend, make_twin(MB, None), rate_hz=RATE_HZ)
            _lie_after(emu, lie, then=then, replies=1 if then else None)
            with pytest.raises(BridgeFault) as exc:
                arm.move_to([1.5, 0.0, 0.0], timeout_s=20)
            raised = time.monotonic()
            with pytest.raises(BridgeFault):
                arm.command([0.5, 0.0, 0.0])                     # latched
            time.sleep(0.2)
            tail = _after_lie(emu)
    finally:
        emu.stop()
    assert exc.value.kind == "clock" and "age of" in str(exc.value) and "the arm was stopped" in str(exc.value)
    assert tail == ["BRAKE"], tail                                # no MOVE after the lie: one BRAKE
    assert "MOVE" in [m.verb for m in emu.received[:emu.lies_sent[0]]]
    assert raised - backend.clock() < 1.0


@pytest.mark.parametrize("offset,kind", [(100.0, "clock"), (1.5, "clock"), (0.01, "clock"), (float("nan"), "clock"),
                                         (float("inf"), "clock"), (float("-inf"), "clock"), (-1.0, "clock")])
def test_a_device_clock_that_lies_is_a_fault_on_any_backend(make_twin, offset, kind):
    """The safety layer's own rule, on a backend that reports whatever time its device claims
    (the simulated arm's ``time_offset_s``): nothing is sent after the lying sample."""
    b = SimBackend(PS, None, realtime=False, seed=1)
    b.connect()
    arm = SafeArm(b, make_twin(PS, None))
    arm.move_to([0.2, 0.2, 0.2])
    sent = len(b.written)
    b.faults.time_offset_s = offset
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([1.0, 0.5, -0.5])
    assert exc.value.kind == kind, exc.value
    assert len(b.written) == sent and b.n_stops >= 1              # stopped before any further command
    arm.clear_fault()
    b.faults.time_offset_s = 0.0
    assert np.allclose(arm.move_to([0.1, 0.1, 0.1]).q, 0.1, atol=0.02)


def test_a_device_clock_far_behind_is_stale_from_the_start(make_twin):
    b = SimBackend(PS, None, realtime=False, seed=1, faults={"time_offset_s": -1.0})
    b.connect()
    arm = SafeArm(b, make_twin(PS, None))
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([1.0, 0.5, -0.5])
    assert exc.value.kind == "stale" and len(b.written) == 0


def test_a_timestamp_that_goes_back_is_a_fault(make_twin):
    b = SimBackend(PS, None, realtime=False, seed=1)
    b.connect()
    arm = SafeArm(b, make_twin(PS, None))
    arm.move_to([0.2, 0.2, 0.2])
    b.faults.time_offset_s = -0.1                 # the device's clock jumps back 100 ms (still fresh)
    with pytest.raises(BridgeFault, match="before the one it follows") as exc:
        arm.move_to([1.0, 0.5, -0.5])
    assert exc.value.kind == "clock"


def test_the_deadline_runs_on_the_host_clock(make_twin):
    """A plausible lag (30 ms behind) counts against the deadline; the message gives the age of
    the last valid sample on the host's clock."""

    class SilentAfter(SimBackend):
        silent_after = 10 ** 9

        def read(self):
            s = super().read()
            self.silent_after -= 1
            if self.silent_after < 0:
                return type(s)(s.t, s.q, s.dq, s.seq, False)
            return s

    b = SilentAfter(PS, None, realtime=False, seed=1, faults={"time_offset_s": -0.03})
    b.connect()
    arm = SafeArm(b, make_twin(PS, None), max_missed=10 ** 6)   # only the deadline can stop it
    arm.move_to([0.2, 0.2, 0.2])
    b.silent_after = 3
    t_last = b.clock()
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([1.0, 0.5, -0.5])
    assert exc.value.kind == "timeout"
    waited_ms = float(str(exc.value).split("no valid feedback for ")[1].split(" ms")[0])
    assert 250 <= waited_ms <= 250 + 30 + 2 * 10 + 1             # the limit, the lag and two cycles at most
    assert b.clock() - t_last <= 0.25 + 0.1


def test_mirror_stops_on_a_future_sample_and_logs_it(make_twin, tmp_path):
    b = SimBackend(PS, None, realtime=False, seed=1)
    b.connect()
    twin = make_twin(PS, None)
    log = tmp_path / "m.csv"
    stats = mirror(b, twin, rate_hz=100, duration_s=0.2, log_path=log)
    b.faults.time_offset_s = 5.0
    with pytest.raises(BridgeFault) as exc:
        mirror(b, twin, rate_hz=100, duration_s=10, log_path=log)
    assert exc.value.kind == "clock" and "in the future" in str(exc.value)
    rows = list(csv.DictReader(io.StringIO(log.read_text())))
    assert len(rows) == stats.samples + 1 and "clock" in rows[-1]["flags"].split("|")
    assert b.clock() < 0.3 and b.n_stops >= 2


@pytest.mark.parametrize("rate,duration", [(0.2, 1.0), (0.01, 0.5), (10_000.0, 0.01)])
def test_mirror_ends_at_its_duration_whatever_the_rate(make_twin, rate, duration):
    b = SimBackend(PS, None, realtime=False, seed=1)
    b.connect()
    stats = mirror(b, make_twin(PS, None), rate_hz=rate, duration_s=duration)
    assert duration - 1e-9 <= b.clock() <= duration + 1e-6        # a period past the end is cut short
    assert stats.samples == min(int(round(duration * rate)), 10**9) + 1 if rate * duration >= 1 else stats.samples == 2


# --- every command that moves an arm, on a lying board -----------------------------------------
def _moves(tmp_path, port, name):
    """argv of each command that moves the Makeblock arm (the board at ``port``)."""
    mb = ["--backend", "makeblock", "--port", port]
    path = tmp_path / "path.npz"
    np.savez(path, path_q=np.linspace([0.0, 0.0, 0.0], [1.4, 0.8, 0.0], 40), robot="makeblock-rrp")
    (tmp_path / "poses.csv").write_text("q1,q2,q3\n1.2,0.5,0.0\n-1.0,0.5,0.0\n")
    (tmp_path / "tcp.csv").write_text("0.1,0.1,0.0\n0.1,0.1,0.0\n")
    return {
        "mirror": ["mirror", "makeblock-rrp", *mb, "--scene", "none", "--duration", "30", "--quiet"],
        "measure": ["measure", "makeblock-rrp", *mb, "--scene", "none", "--plan-bins", "8", "--poses",
                    tmp_path / "poses.csv", "--tcp", tmp_path / "tcp.csv", "-o", tmp_path / "meas.csv"],
        "execute": ["execute", path, *mb, "--scene", "none", "--log", tmp_path / "exec.csv"],
        "pick-place": ["pick-place", "makeblock-rrp", "--pick", "0.19", "0.03", "-0.05", "--place", "0.19", "-0.03",
                       "-0.05", "--approach", "0.005", "--bins", "12", *mb],
        "execute-task": ["execute", tmp_path / "task.npz", *mb],
    }[name]


@pytest.fixture(scope="module")
def task_file(tmp_path_factory):
    """A pick-and-place task for the Makeblock arm, planned without an arm."""
    from armtwin.cli import main

    out = tmp_path_factory.mktemp("task") / "task.npz"
    assert main(["pick-place", "makeblock-rrp", "--pick", "0.19", "0.03", "-0.05", "--place", "0.19", "-0.03", "-0.05",
                 "--approach", "0.005", "--bins", "12", "-o", str(out)]) == 0
    return out


@pytest.mark.parametrize("command", ["mirror", "measure", "execute", "pick-place", "execute-task"])
@pytest.mark.parametrize("lie", [-100000, -1500, "4294967290"], ids=["-100s", "-1.5s", "wrapped"])
def test_every_command_that_moves_the_arm_stops_on_a_lie(cli, tmp_path, task_file, command, lie):
    import shutil

    shutil.copy(task_file, tmp_path / "task.npz")
    emu = FirmwareEmulator(watchdog_ms=0, gripper=True).start()
    try:
        _lie_after(emu, lie, verb="READ" if command == "mirror" else "MOVE", count=20 if command == "mirror" else 5)
        t0 = time.monotonic()
        _, err = cli(*_moves(tmp_path, emu.port, command))
        took = time.monotonic() - t0
        time.sleep(0.2)
        tail = _after_lie(emu)
    finally:
        emu.stop()
    assert "clock: the board on" in err and "age of" in err, err
    assert "MOVE" not in tail and tail.count("BRAKE") >= 1, tail      # nothing moved after the lie
    assert len(tail) <= 3, tail                                         # BRAKE (and the close's own)
    assert took < 60


def test_the_emulate_command_lies_then_goes_silent(cli, child_env, tmp_path):
    """``armtwin emulate --fault age --count 1 --then silent``: the board of the report; the host
    stops at the lie and the emulator counts no MOVE after it."""
    emu = subprocess.Popen([sys.executable, "-m", "armtwin", "emulate", "makeblock", "--fault", "age", "--age",
                            "-100000", "--count", "1", "--then", "silent", "--after", "1.5"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env)
    try:
        assert emu.stdout is not None
        port = emu.stdout.readline().strip()
        path = tmp_path / "path.npz"
        swing = np.concatenate([np.linspace([0.0, 0.0, 0.0], [1.5, 0.0, 0.0], 100),
                                np.linspace([1.5, 0.0, 0.0], [-1.5, 0.0, 0.0], 200)])     # about 6 s
        np.savez(path, path_q=swing, robot="makeblock-rrp")
        _, err = cli("execute", path, "--backend", "makeblock", "--port", port, "--scene", "none")
        assert "clock: the board on" in err and "an age of -100000 ms" in err
    finally:
        emu.terminate()
        _, emu_err = emu.communicate(timeout=10)
    assert "after the first lying reply, 0 of them MOVE" in emu_err, emu_err


@pytest.mark.parametrize("argv,needle", [
    (["--then", "silent"], "--then follows a limited lie"),
    (["--fault", "garble", "--count", "2", "--then", "silent"], "--then follows a limited lie"),
    (["--fault", "age", "--age", "two words"], "argument --age"),
    (["--fault", "age", "--age", "x" * 16], "argument --age"),
    (["--count", "0"], "argument --count"),
])
def test_emulate_fault_options_are_checked(cli, argv, needle):
    _, err = cli("emulate", "makeblock", *argv)
    assert needle in err
