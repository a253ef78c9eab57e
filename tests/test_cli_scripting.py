"""The command line as scripts use it: ``--json`` everywhere in one style, ``fk`` on many joint
states at once, one name per meaning (``-o/--output``, ``--view-port`` apart from the serial
``--port``, joint states as ``--q``/``--start``/``--home`` with one value per joint), hardware
commands that check the arm before planning, a failed first ``measure`` that leaves no file, and
``rehome`` on the emulated Makeblock board."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import build_parser, main
from armtwin.urdf import load_robot

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


def _json(capsys, argv, status: int = 0) -> dict:
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == status, (argv, err)
    doc = json.loads(out)
    assert doc["command"] == argv[0]
    return doc


def _style(doc: dict, ps) -> None:
    """The one JSON style: command, robot, joint names and units, then the fields."""
    assert list(doc)[:4] == ["command", "robot", "joint_names", "joint_units"]
    assert doc["robot"] == ps.name and doc["joint_names"] == list(ps.family.joint_names)
    assert doc["joint_units"] == [ps.family.joint_unit(j) for j in range(ps.family.n_joints)]


@pytest.mark.parametrize("robot", ROBOTS)
def test_robot_commands_print_one_json_object(robot, tmp_path, capsys):
    ps = load_robot(robot)
    urdf = _json(capsys, ["urdf", robot, "-o", tmp_path / "r.urdf", "--json"])
    _style(urdf, ps)
    assert urdf["bytes"] == (tmp_path / "r.urdf").stat().st_size and urdf["links"][-1] == "tcp"
    q = (ps.lower + 0.3 * (ps.upper - ps.lower)).tolist()
    fk = _json(capsys, ["fk", robot, *q, "--json"])
    _style(fk, ps)
    np.testing.assert_allclose(fk["tcp_symbolic_m"], ps.tcp(np.array(q)), atol=1e-12)
    check = _json(capsys, ["check", robot, "--samples", "50", "--json"])
    _style(check, ps)
    assert check["ok"] is True and check["checks"] and all(c["ok"] for c in check["checks"])
    render = _json(capsys, ["render", robot, "--q", *ps.home.tolist(), "--size", "64x48", "-o", tmp_path / "r.png",
                            "--json"])
    _style(render, ps)
    assert render["collision"] is False and (render["width"], render["height"]) == (64, 48)
    np.testing.assert_allclose(render["tcp_m"], ps.tcp(ps.home))
    poses = _json(capsys, ["suggest-poses", robot, "-n", "3", "--bins", "5", "--plan-bins", "10", "--json"])
    _style(poses, ps)
    assert np.shape(poses["poses"]) == (3, 3) and poses["candidates"] <= poses["grid_states"] == 125
    with pytest.raises(SystemExit):
        build_parser().parse_args(["urdf", robot, "--json", "--output"])   # -o needs its file


@pytest.mark.parametrize("robot", ROBOTS)
def test_arm_commands_print_one_json_object(robot, tmp_path, capsys):
    ps = load_robot(robot)
    sim = ["--backend", "sim", "--fast", "--seed", "1", "--scene", "none"]
    mirror = _json(capsys, ["mirror", robot, *sim, "--duration", "0.2", "--motion", "none", "--json"])
    _style(mirror, ps)
    assert mirror["samples"] >= 15 and mirror["invalid"] == 0
    q_mid = ps.lower + 0.55 * (ps.upper - ps.lower)
    (tmp_path / "p.csv").write_text("q1,q2,q3\n" + ",".join(map(repr, map(float, q_mid.tolist()))) + "\n")
    meas = _json(capsys, ["measure", robot, *sim, "--poses", tmp_path / "p.csv", "-o", tmp_path / "m.csv",
                          "--plan-bins", "10", "--json"])
    _style(meas, ps)
    assert (meas["rows_before"], meas["rows_new"], meas["rows_total"]) == (0, 1, 1)
    path = np.array([ps.home, q_mid])
    np.savez(tmp_path / "path.npz", path_q=path, robot=robot)
    ex = _json(capsys, ["execute", tmp_path / "path.npz", *sim, "--json"])
    _style(ex, ps)
    assert ex["ok"] is True and ex["fault"] is None and ex["faults"] == []
    np.testing.assert_allclose(ex["final_q"], q_mid, atol=0.011)
    assert ex["tcp_error_m"] < 0.01 and ex["measured_tcp_m"] is not None
    home = _json(capsys, ["rehome", robot, *sim, "--plan-bins", "10", "--json"])
    _style(home, ps)
    np.testing.assert_allclose(home["final_q"], ps.home, atol=0.011)


def test_fk_on_many_joint_states_from_a_file_and_stdin(tmp_path, capsys, monkeypatch):
    import io

    ps = load_robot("hebi-rrr")
    Q = np.array([[1.06, 0.59, -0.88], [0.0, 0.0, 0.0], [0.1, 0.2, 0.3]])
    text = "q1,q2,q3\n" + "\n".join(" ".join(map(repr, map(float, q))) for q in Q) + "\n# a comment\n\n"
    (tmp_path / "q.csv").write_text(text)
    assert main(["fk", "hebi-rrr", str(tmp_path / "q.csv")]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0] == "joint1,joint2,joint3,x,y,z,twin_x,twin_y,twin_z,collides" and len(rows) == 4
    got = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    np.testing.assert_allclose(got[:, :3], Q)
    np.testing.assert_allclose(got[:, 3:6], ps.tcp(Q), atol=1e-9)
    np.testing.assert_allclose(got[:, 6:9], ps.tcp(Q), atol=1e-6)
    monkeypatch.setattr("sys.stdin", io.StringIO(text))
    doc = _json(capsys, ["fk", "hebi-rrr", "-", "--json"])
    assert doc["states"] == 3 and np.allclose(doc["tcp_symbolic_m"], got[:, 3:6], atol=1e-8)
    for bad, needle in (("1,2\n", "line 1 must be 3 numbers"), ("0,0,0\n0,x,0\n", "line 2: expected 3 numbers"),
                        ("0,0,9\n", "line 1: joint 3"), ("# nothing\n", "holds no joint state")):
        monkeypatch.setattr("sys.stdin", io.StringIO(bad))
        assert main(["fk", "hebi-rrr", "-"]) == 2
        assert needle in capsys.readouterr().err
    assert main(["fk", "hebi-rrr", "--set", "l3=0.27", "0", "0", "0"]) == 0     # options before the values
    assert "twin" in capsys.readouterr().out


def test_one_name_per_meaning():
    parse = build_parser().parse_args
    assert parse(["demo", "-o", "d1"]).out == parse(["demo", "--output", "d1"]).out == parse(["demo", "--out", "d1"]).out
    assert parse(["view", "hebi-rrr", "--view-port", "8080"]).view_port == 8080
    assert parse(["view", "hebi-rrr", "--port", "8080"]).view_port == 8080          # the older spelling
    assert parse(["demo", "--view-port", "8081"]).view_port == 8081
    m = parse(["mirror", "makeblock-rrp", "--backend", "makeblock", "--port", "/dev/ttyUSB0", "--view",
               "--view-port", "8082"])
    assert (m.port, m.view_port) == ("/dev/ttyUSB0", 8082)
    assert parse(["execute", "p.npz", "--view", "--view-port", "8083"]).view_port == 8083
    for argv in (["render", "hebi-rrr", "--q", "0", "0", "0", "-o", "x.png"], ["run", "p.npz", "--start", "0", "0", "0"],
                 ["view", "hebi-rrr", "--start", "0", "0", "0"], ["execute", "p.npz", "--start", "0", "0", "0"],
                 ["pick-place", "hebi-rrr", "--pick", "0", "0", "0", "--place", "0", "0", "0", "--home", "0", "0", "0"]):
        ns = parse(argv)
        assert [0.0, 0.0, 0.0] in (ns.q if hasattr(ns, "q") else None, getattr(ns, "start", None),
                                   getattr(ns, "home", None))


def test_a_joint_state_of_the_wrong_length_is_one_clear_error(tmp_path, capsys):
    assert main(["render", "hebi-rrr", "--q", "0", "0", "-o", str(tmp_path / "x.png")]) == 2
    assert "--q must be 3 numbers (joint1, joint2, joint3, base to tip)" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_pick_place_on_an_arm_checks_the_port_before_planning(monkeypatch, capsys):
    import armtwin.rl.pickplace as pickplace

    def no_planning(*a, **k):
        raise AssertionError("planned before the arm was reached")

    monkeypatch.setattr(pickplace, "plan_pick_place", no_planning)
    code = main(["pick-place", "makeblock-rrp", "--pick", "0.19", "0.03", "-0.05", "--place", "0.19", "-0.03", "-0.05",
                 "--backend", "makeblock", "--port", "/dev/armtwin-no-such-port"])
    assert code == 2 and "/dev/armtwin-no-such-port" in capsys.readouterr().err


def test_a_failed_first_measure_leaves_no_file_and_a_failed_resume_keeps_the_rows(tmp_path, capsys):
    ps = load_robot("hebi-rrr")
    from armtwin.twin import Twin, load_scene

    with Twin(ps, load_scene("default", family="rrr")) as twin:
        rng = np.random.default_rng(0)
        Q = rng.uniform(ps.lower, ps.upper, (400, 3))
        bad = Q[twin.check_batch(Q)[0]][0]                     # a pose inside an obstacle
    good = ps.lower + 0.55 * (ps.upper - ps.lower)
    (tmp_path / "p.csv").write_text("q1,q2,q3\n" + ",".join(map(repr, map(float, bad.tolist()))) + "\n")
    out = tmp_path / "m.csv"
    sim = ["measure", "hebi-rrr", "--backend", "sim", "--fast", "--plan-bins", "10", "-o", str(out)]
    assert main([*sim, "--poses", str(tmp_path / "p.csv")]) == 2
    assert "collides" in capsys.readouterr().err and not out.exists()
    (tmp_path / "p.csv").write_text("q1,q2,q3\n" + ",".join(map(repr, map(float, good.tolist()))) + "\n")
    assert main([*sim, "--poses", str(tmp_path / "p.csv")]) == 0
    before = out.read_text()
    (tmp_path / "p.csv").write_text("q1,q2,q3\n" + "\n".join(",".join(map(repr, map(float, q.tolist()))) for q in (good, bad)) + "\n")
    assert main([*sim, "--poses", str(tmp_path / "p.csv")]) == 2
    capsys.readouterr()
    assert out.read_text() == before and len(before.splitlines()) == 2   # the rows of the earlier run stay


@pytest.mark.parametrize("zero", [False, True], ids=["home", "zero"])
def test_rehome_on_the_emulated_board(zero, capsys):
    from armtwin.bridge import FirmwareEmulator

    ps = load_robot("makeblock-rrp")
    start = np.array([0.3, -0.4, -0.01])
    emu = FirmwareEmulator(watchdog_ms=500)
    deg = np.degrees((start - ps.mapping_offset) / ps.mapping_scale)
    emu.angles, emu.targets = [float(d) for d in deg], [float(d) for d in deg]
    emu.start()
    try:
        doc = _json(capsys, ["rehome", "makeblock-rrp", "--backend", "makeblock", "--port", emu.port, "--plan-bins", "10",
                             *(["--zero"] if zero else []), "--json"])
        moves = [c for c in emu.received if getattr(c, "verb", None) == "MOVE"]
        angles = list(emu.angles)
    finally:
        emu.stop()
    assert doc["zeroed"] is zero
    np.testing.assert_allclose(doc["final_q"], ps.home, atol=0.011)
    assert np.allclose(angles, 0.0, atol=0.6)
    assert bool(moves) is not zero                               # --zero moves nothing


def test_execute_json_reports_the_fault_that_stopped_the_arm(tmp_path, capsys):
    """A board that falls silent mid-path: one JSON object (ok false, the fault's kind, the last
    feedback) on stdout, then the one-line error, exit 2."""
    import threading
    import time

    from armtwin.bridge import FirmwareEmulator

    ps = load_robot("makeblock-rrp")
    np.savez(tmp_path / "path.npz", path_q=np.array([ps.home, [0.6, 0.9, -0.02]]), robot="makeblock-rrp")
    emu = FirmwareEmulator(watchdog_ms=500).start()
    done = threading.Event()

    def silence_after_some_moves():
        while not done.is_set():
            if sum(getattr(c, "verb", None) == "MOVE" for c in list(emu.received)) >= 20:
                emu.silent = True
                return
            time.sleep(0.01)

    watcher = threading.Thread(target=silence_after_some_moves, daemon=True)
    watcher.start()
    try:
        code = main(["execute", str(tmp_path / "path.npz"), "--backend", "makeblock", "--port", emu.port,
                     "--scene", "none", "--json"])
    finally:
        done.set()
        watcher.join()
        emu.stop()
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert code == 2 and err.startswith("armtwin: error: ") and len(err.splitlines()) == 1
    assert doc["command"] == "execute" and doc["ok"] is False and doc["fault"] in ("timeout", "stale", "frozen")
    assert doc["fault"] in err and len(doc["final_q"]) == 3 and doc["faults"]
