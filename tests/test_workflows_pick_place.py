"""Pick-and-place from the command line on both robots: in the twin, on the simulated arm (its
gripper simulated), on the HEBI backend (hebi-py's imitation group) with a serial gripper on the
firmware emulator, and the task file that execute runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import main

TASKS = {
    "hebi-rrr": ["--pick", "0.3", "-0.1", "0.1", "--place", "0.15", "0.3", "0.15"],
    "makeblock-rrp": ["--pick", "0.17", "0.05", "-0.09", "--place", "0.08", "0.12", "-0.07"],
}
LEGS = ["pre-grasp", "approach", "grip", "lift", "pre-place", "lower", "release", "retreat", "home"]


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def _border_pixels(gif) -> np.ndarray:
    """The two outermost pixel rows and columns of every frame of ``gif``, (N, 3) RGB."""
    from PIL import Image

    out = []
    with Image.open(gif) as im:
        for i in range(getattr(im, "n_frames", 1)):
            im.seek(i)
            a = np.asarray(im.convert("RGB"))
            out += [a[:2].reshape(-1, 3), a[-2:].reshape(-1, 3), a[:, :2].reshape(-1, 3), a[:, -2:].reshape(-1, 3)]
    return np.concatenate(out)


@pytest.mark.parametrize("robot", sorted(TASKS))
def test_pick_place_in_the_twin_and_on_the_simulated_arm(robot, tmp_path, capsys):
    gif = tmp_path / "task.gif"
    assert main(["pick-place", robot, *TASKS[robot], "--json", "--render", str(gif)]) == 0
    r = _json(capsys)
    # the camera is fitted to the whole task: no frame cuts the arm, an obstacle or the object
    # (the border is the light table and sky only; hebi-rrr's raised arm used to leave the picture)
    assert _border_pixels(gif).min() > 180
    assert r["ok"] and [s["name"] for s in r["stops"]] == LEGS
    assert r["pick_error_m"] < 1e-4 and r["place_error_m"] < 1e-4
    assert [e["action"] for e in r["gripper"]] == ["close", "open"]
    task = tmp_path / "task.npz"
    assert main(["pick-place", robot, *TASKS[robot], "--backend", "sim", "--fast", "--json", "-o", str(task)]) == 0
    r = _json(capsys)
    assert r["ok"] and r["backend"] == "sim"
    assert r["pick_error_m"] < 0.002 and r["place_error_m"] < 0.002
    events = r["gripper"]
    assert [e["action"] for e in events] == ["close", "open"] and events[0]["grasped"] is True
    assert 0 < events[0]["t"] < events[1]["t"] < r["seconds"]
    from armtwin.urdf import load_params

    with np.load(task) as saved:           # the family's held sphere (makeblock-rrp's is half hebi-rrr's)
        assert float(saved["held_radius"]) == load_params(robot).family.task_held_radius
    place = [float(v) for v in TASKS[robot][5:8]]
    assert np.linalg.norm(np.array(r["object_final_m"]) - place) < 0.002       # the object was carried there
    # the task file: execute runs the same path with the gripper
    log = tmp_path / "run.csv"
    assert main(["execute", str(task), "--backend", "sim", "--fast", "--log", str(log)]) == 0
    out = capsys.readouterr().out
    assert "2 gripper actions" in out and "gripper close" in out and "gripper open" in out
    assert len(log.read_text().splitlines()) > 100


def test_a_wrong_true_arm_misses_the_object_and_exits_1(capsys):
    """The twin's plan on a true arm 2 cm longer: the sequence completes, but the simulated
    gripper closes on nothing: ok is false and the exit status 1."""
    assert main(["pick-place", "hebi-rrr", *TASKS["hebi-rrr"], "--backend", "sim", "--fast", "--true-set",
                 "l3=0.28", "--json"]) == 1
    r = _json(capsys)
    assert r["ok"] is False and r["gripper"][0]["grasped"] is False and r["pick_error_m"] > 0.01


@pytest.mark.parametrize("argv, words", [
    (["hebi-rrr", "--pick", "0.2", "-0.22", "0.2", "--place", "0.15", "0.3", "0.15", "--approach", "0.12"],
     ["free vertical approach", "pick point", "free room above it is 25 mm"]),   # the ball sits right above
    (["makeblock-rrp", "--pick", "0.12", "0.09", "-0.08", "--place", "0.08", "0.12", "-0.07"],
     ["pick point", "inside obstacle 'block'"]),
    (["makeblock-rrp", "--pick", "0.17", "0.05", "-0.09", "--place", "0.08", "0.12", "-0.112"],
     ["place point", "'ground'"]),                                        # the held object would hit the table
])
def test_a_refused_task_is_one_error(argv, words, capsys):
    assert main(["pick-place", *argv, "--backend", "sim", "--fast"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("armtwin: error:") and err.count("\n") == 1
    for w in words:
        assert w in err, err


def test_pick_place_on_the_hebi_backend_with_a_serial_gripper(monkeypatch, capsys):
    """The HEBI arm (hebi-py's imitation group behind the registry) and the paper's serial
    gripper on --gripper-port (the firmware emulator on a pty)."""
    from armtwin.bridge import BACKENDS, FirmwareEmulator, HebiBackend
    from armtwin.bridge.hebi_backend import import_hebi

    try:
        hebi = import_hebi()
    except Exception:              # pragma: no cover - hebi-py has x86-64 wheels only
        pytest.skip("hebi-py is not installed")

    monkeypatch.setitem(BACKENDS, "hebi", lambda ps, **kw: HebiBackend(ps, group=hebi.util.create_imitation_group(3)))
    emu = FirmwareEmulator(gripper=True, watchdog_ms=0).start()
    try:
        code = main(["pick-place", "hebi-rrr", "--pick", "0.3", "-0.1", "0.1", "--place", "0.3", "0.05", "0.1",
                     "--approach", "0.02", "--backend", "hebi", "--gripper-port", emu.port, "--json"])
        r = _json(capsys)
        grips = [m.args for m in emu.received if m.verb == "GRIP"]
    finally:
        emu.stop()
    assert code == 0 and r["ok"] and r["backend"] == "hebi"
    assert grips == [("CLOSE",), ("OPEN",)] and emu.grip_state == "OPEN"
    assert [e["state"] for e in r["gripper"]] == ["CLOSED", "OPEN"]
    assert r["pick_error_m"] < 0.002 and r["place_error_m"] < 0.002


def test_the_makeblock_board_drives_its_gripper_over_the_arm_link():
    """A task piece on the Makeblock backend: the gripper commands go over the arm's own serial
    link (the emulator built with the gripper), between the motions."""
    from armtwin.bridge import FirmwareEmulator, MakeblockBackend, SafeArm, open_gripper
    from armtwin.twin import Twin, load_scene
    from armtwin.urdf import load_params
    from armtwin.workflows.pick_place import run_task, split_at_events
    from armtwin.workflows.travel import settle_tolerance

    ps = load_params("makeblock-rrp")
    emu = FirmwareEmulator(gripper=True, watchdog_ms=0).start()
    try:
        backend = MakeblockBackend(ps, emu.port, timeout_s=0.05, ready_timeout_s=0.5)
        with Twin(ps, load_scene("default", family="rrp")) as twin, backend:
            gripper = open_gripper(backend)
            path = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, -0.002], [0.1, 0.0, -0.004]])
            r = run_task(SafeArm(backend, twin), gripper, split_at_events(path, [(1, "close"), (2, "open")]),
                         held_radius=0.01, settle_tol=settle_tolerance(ps, 0.0005))   # finer than a degree
        grips = [m.args for m in emu.received if m.verb == "GRIP"]
        moves = [m for m in emu.received if m.verb == "MOVE"]
    finally:
        emu.stop()
    assert grips == [("CLOSE",), ("OPEN",)]
    assert [e["action"] for e in r["gripper"]] == ["close", "open"]
    assert np.allclose(r["final_q"], path[-1], atol=0.02)
    # the servo speed follows the motion: the linear axis' 6 mm/s ramp is 45 rpm on its lead screw
    # (the old fixed 10 rpm could not keep up), at most the firmware's 50 rpm
    speeds = [float(m.args[3]) for m in moves]
    assert 45.0 <= min(speeds) and max(speeds) <= 50.0
