"""Class 4 (round two): damaged files and odd numbers, one line and exit 2 each.

``execute`` of a truncated or garbage policy file once raised ``BadZipFile``, a task file with a
flipped byte ``Bad CRC-32``; ``held_radius`` of shape (2,) and string ``gripper_index`` were numpy
errors, ``meta`` nested 100000 deep a RecursionError; a robot TOML with a 400- or 5000-digit
integer or 200000 nested arrays, a CSV cell of more than 131072 characters, sigmas of 1e-300,
``mirror --rate 1e-300`` / ``--latency 1e308`` and ``train --tolerance 1e308`` all ended in
tracebacks or warnings. Both robots where a robot is involved."""

from __future__ import annotations

import json
import os
import struct
import zipfile

import numpy as np
import pytest

from armtwin.rl.envs.defaults import FAMILY_DEFAULTS
from armtwin.urdf import load_robot
from _npz import edited_npz

ROBOTS = {"hebi-rrr": "rrr", "makeblock-rrp": "rrp"}


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def files(request, tmp_path_factory):
    """A policy and a task file of each robot, planned once."""
    from armtwin.cli import main

    robot = request.param
    d = tmp_path_factory.mktemp("files")
    task = FAMILY_DEFAULTS[ROBOTS[robot]]
    goal = task["pick"]
    assert main(["train", robot, "--goal", *map(str, goal), "--bins", "8", "--tolerance", "0.1", "--no-cache",
                 "-o", str(d / "p.npz")]) == 0
    assert main(["pick-place", robot, "--pick", *map(str, task["pick"]), "--place", *map(str, task["place"]),
                 "--bins", "12", "--no-cache", "-o", str(d / "t.npz")]) == 0
    return robot, d


def _flip(data: bytes, at: int) -> bytes:
    return data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1:]


def _member_offset(path, name) -> int:
    """Where entry ``name``'s data starts in the archive (past its local header)."""
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(name + ".npy")
    raw = open(path, "rb").read()
    n, m = struct.unpack("<HH", raw[info.header_offset + 26:info.header_offset + 30])
    return info.header_offset + 30 + n + m


def _damaged(d, name, kind):
    src = d / name
    raw = src.read_bytes()
    out = d / f"{kind}-{name}"
    if kind == "truncated":
        out.write_bytes(raw[: len(raw) // 2])
    elif kind == "garbage":
        out.write_bytes(os.urandom(len(raw)))
    elif kind == "empty":
        out.write_bytes(b"")
    elif kind == "zip header only":
        out.write_bytes(b"PK\x03\x04" + os.urandom(200))
    elif kind == "flipped byte":          # inside the path (task) or the collision bits (policy): a CRC error
        entry = "path_q" if name == "t.npz" else "collides"
        out.write_bytes(_flip(raw, _member_offset(src, entry) + 200))
    elif kind == "flipped byte in the directory":
        out.write_bytes(_flip(raw, len(raw) - 30))
    return out


@pytest.mark.parametrize("kind", ["truncated", "garbage", "empty", "zip header only", "flipped byte",
                                  "flipped byte in the directory"])
@pytest.mark.parametrize("name", ["p.npz", "t.npz"])
def test_a_damaged_archive_is_one_line(files, cli, kind, name):
    robot, d = files
    bad = _damaged(d, name, kind)
    readers = [["execute", bad, "--backend", "sim", "--fast"]]
    if name == "p.npz":
        readers += [["run", bad], ["explain", bad]]
    for argv in readers:
        _, err = cli(*argv)
        assert str(bad) in err and ("not a readable" in err or "damaged" in err or "not a policy file" in err
                                    or "neither a policy" in err), (argv, err)


def test_older_formats_ask_to_plan_or_train_again(files, cli, tmp_path):
    robot, d = files
    for fmt in ("armtwin-task-1", "armtwin-task-2"):
        _, err = cli("execute", edited_npz(d / "t.npz", tmp_path / f"{fmt}.npz", format=np.array(fmt)),
                     "--backend", "sim", "--fast")
        assert f"older format {fmt}" in err and "plan it again" in err
    with np.load(d / "p.npz") as z:
        meta = json.loads(str(z["meta"]))
    old = edited_npz(d / "p.npz", tmp_path / "p2.npz", meta=np.array(json.dumps(dict(meta, format="armtwin-policy-2"))))
    _, err = cli("run", old)
    assert "older format armtwin-policy-2" in err and "retrain" in err


def _task_edits(n):
    return {
        "held_radius of shape (2,)": (dict(held_radius=np.array([0.01, 0.02])), "held_radius holds float64 of shape (2,)"),
        "held_radius as text": (dict(held_radius=np.array("big")), "held_radius holds <U3"),
        "held_radius of 1 km": (dict(held_radius=np.array(1000.0)), "held_radius must be > 0 m and at most 1 m"),
        "gripper_index as strings": (dict(gripper_index=np.array(["1", "2"])), "gripper_index holds <U1"),
        "gripper_index as floats": (dict(gripper_index=np.array([1.5, 2.0])), "gripper_index holds float64"),
        "gripper_index of 2 dimensions": (dict(gripper_index=np.zeros((2, 2), np.int64)), "in 1 dimension"),
        "gripper_action numbers": (dict(gripper_action=np.array([1, 2])), "gripper_action holds int"),
        "pick of 2 numbers": (dict(pick=np.array([0.1, 0.2])), "pick holds float64 of shape (2,)"),
        "place 1e300 away": (dict(place=np.array([1e300, 0.0, 0.0])), "is implausible"),
        "robot as a number": (dict(robot=np.array(5)), "robot holds int"),
        "path as text": (dict(path_q=np.array([["a", "b", "c"]] * n)), "path_q must be finite joint states"),
        "path of 4 joints": (dict(path_q=np.zeros((n, 4))), "path_q has 4 joints named joint1, joint2, joint3; the stored robot"),
        "format as bytes": (dict(format=np.array(b"armtwin-task-3")), "format holds |S14"),
        "scene nested 100000 deep": (dict(scene=np.array("[" * 100_000 + "]" * 100_000)), "the task file's scene is damaged"),
        "ps_toml with 200000 nested arrays": (dict(ps_toml=np.array("x = " + "[" * 200_000 + "]" * 200_000)),
                                              "nested too deeply"),
        "an unknown entry": (dict(notes=np.zeros(3)), "unknown entries notes"),
        "an object array": (dict(pick=np.array([0.1, None, 0.1], dtype=object)), "never holds Python objects"),
    }


def test_wrong_shapes_and_types_in_a_task_file_are_one_line(files, cli, tmp_path):
    robot, d = files
    with np.load(d / "t.npz") as z:
        n = len(z["path_q"])
    for i, (name, (changes, needle)) in enumerate(_task_edits(n).items()):
        bad = edited_npz(d / "t.npz", tmp_path / f"edit{i}.npz", changes)
        _, err = cli("execute", bad, "--backend", "sim", "--fast")
        assert needle in err, (name, err)


def _policy_edits(meta):
    return {
        "meta nested 100000 deep": (dict(meta=np.array("[" * 100_000 + "]" * 100_000)), "nested too deeply"),
        "meta with a 5000-digit number": (dict(meta=np.array(json.dumps(meta)[:-1] + ', "x": ' + "9" * 5000 + "}")),
                                          "not JSON"),
        "bins as text": (dict(bins=np.array(["8", "8", "8"])), "bins holds <U1"),
        "bins of 10^9 states": (dict(bins=np.array([1000, 1000, 1000])), "damaged policy file"),
        "an object meta": (dict(meta=np.array([{"a": 1}], dtype=object)), "never holds Python objects"),
    }


def test_damaged_entries_of_a_policy_are_one_line(files, cli, tmp_path):
    robot, d = files
    with np.load(d / "p.npz") as z:
        meta = json.loads(str(z["meta"]))
    for i, (name, (changes, needle)) in enumerate(_policy_edits(meta).items()):
        bad = edited_npz(d / "p.npz", tmp_path / f"p{i}.npz", changes)
        for argv in (["run", bad], ["execute", bad, "--backend", "sim", "--fast"]):
            _, err = cli(*argv)
            assert needle in err, (name, argv, err)


# --- robot and scene files, CSV cells ------------------------------------------------------------
PS = load_robot("hebi-rrr")


@pytest.mark.parametrize("edit,needle", [
    (("l1 = 0.086", "l1 = " + "9" * 400), "lengths.l1 must be a finite number; got an integer of 400 digits"),
    (("l1 = 0.086", "l1 = -" + "9" * 400), "an integer of 400 digits"),
    (("l1 = 0.086", "l1 = " + "9" * 5000), "Exceeds the limit (4300 digits)"),
    (("l1 = 0.086", "l1 = 0.086\nx = " + "[" * 200_000 + "]" * 200_000), "nested too deeply"),
    (("l1 = 0.086", "l1 = 0.086\n" + "a." * 5000 + "b = 1"), "unknown key 'a'"),
    (("l1 = 0.086", "l1 = 1e400"), "lengths.l1 must be finite"),
])
def test_a_robot_toml_with_odd_numbers_is_one_line(tmp_path, cli, edit, needle):
    src = tmp_path / "r.toml"
    text = PS.to_toml()
    assert edit[0] in text
    src.write_text(text.replace(edit[0], edit[1], 1))
    for argv in (["fk", src, "0", "0", "0"], ["train", src, "--goal", "0.3", "0", "0.2", "-o", tmp_path / "p.npz"]):
        _, err = cli(*argv)
        assert needle in err, err


@pytest.mark.parametrize("body,needle", [
    ('[[obstacle]]\nshape = "box"\nsize = [0.1, 0.1, ' + "9" * 400 + ']\nposition = [0.3, 0, 0.1]\n', "size"),
    ('[[obstacle]]\nshape = "sphere"\nradius = 0.1\nposition = [' + "[" * 100_000 + "]" * 100_000 + ']\n',
     "nested too deeply"),
    ('name = "' + "x" * 10 + '"\n[ground]\nz = -' + "9" * 5000 + "\n", "Exceeds the limit"),
])
def test_a_scene_toml_with_odd_numbers_is_one_line(tmp_path, cli, body, needle):
    (tmp_path / "s.toml").write_text(body)
    _, err = cli("check", "hebi-rrr", "--scene", tmp_path / "s.toml")
    assert needle in err, err


@pytest.mark.parametrize("claimed", [0, 1, 3, 2**31, 2**32 - 1])
def test_a_binary_stl_that_miscounts_its_triangles_is_one_line(tmp_path, cli, claimed):
    tri = struct.pack("<12fH", 0, 0, 1, 0.3, 0, 0.1, 0.4, 0, 0.1, 0.3, 0.1, 0.1, 0)
    (tmp_path / "m.stl").write_bytes(b"binary stl" + b"\0" * 70 + struct.pack("<I", claimed) + tri * 2)
    (tmp_path / "s.toml").write_text('[[obstacle]]\nshape = "mesh"\nfile = "m.stl"\nposition = [0, 0, 0]\n')
    _, err = cli("check", "hebi-rrr", "--scene", tmp_path / "s.toml", "--samples", "5")
    assert "m.stl" in err


def _csv(folder, header, rows):
    path = folder / "m.csv"
    path.write_text(header + "\n" + "".join(r + "\n" for r in rows))
    return path


GOOD = ["0.1,0.2,0.3,0.3,0.1,0.2"] * 3


@pytest.mark.parametrize("header,rows,needle", [
    ("q1,q2,q3,x,y,z", ["1" * 140_000 + ",0,0,0,0,0"], "longer than 65536 characters"),
    ("q1,q2,q3,x,y,z,note", [GOOD[0] + ',"' + "x" * 140_000 + '"'], "longer than 65536 characters"),
    ("q1,q2,q3,x,y,z", ["1" * 400 + ",0,0,0,0,0"], "is not finite"),          # 1e400: a long cell shown short
    ("q1,q2,q3,x,y,z", ["0.1,0.2,0.3,1e300,0,0"], "is implausible for a TCP position"),
    ("q1,q2,q3,x,y,z,sx,sy,sz", [g + ",1e-300,1e-300,1e-300" for g in GOOD], "expected a value in 1e-09..1 m"),
    ("q1,q2,q3,x,y,z,sx,sy,sz", [g + ",1e300,1,1" for g in GOOD], "expected a value in 1e-09..1 m"),
    ("q1,q2,q3,x,y,z,sx,sy,sz", [g + ",5e-324,0.001,0.001" for g in GOOD], "standard deviation 4.94066e-324 m"),
    ("q1,q2,q3,x,y,z", ['0.1,0.2,"0.3,0.3",0.1,0.2'], "cells; expected 6"),
    ("q1,q2,q3,x,y,z", ["0.1,0.2,0.3,0.3,0.1,0.2,7"], "the row has 7 cells; expected 6"),
])
def test_odd_measurement_cells_are_one_line(tmp_path, cli, header, rows, needle):
    meas = _csv(tmp_path, header, rows)
    _, err = cli("identify", "hebi-rrr", meas)
    assert needle in err and len(err) < 600, err


def test_the_library_refuses_what_the_files_would(tmp_path):
    """``identify()`` called with arrays: the same limits on sigma and TCP (1e-300 once reached SVD)."""
    from armtwin.errors import ArmtwinError
    from armtwin.identify import identify

    q = np.random.default_rng(1).uniform(PS.lower, PS.upper, (8, 3))
    tcp = PS.tcp(q)
    for kw, needle in (({"sigma": 1e-300}, "within 1e-09..1 m"), ({"sigma": np.inf}, "within"),
                       ({"zero_x": 1e308}, "is implausible"), ({"zero_x": float("nan")}, "finite")):
        with pytest.raises(ArmtwinError, match=needle):
            identify(PS.family, q, tcp, sigma=kw.get("sigma"), zero_x=kw.get("zero_x"))
    with pytest.raises(ArmtwinError, match="within 100 m"):
        identify(PS.family, q, tcp * 1e300)


# --- odd numbers on the command line ---------------------------------------------------------------
SIM = ["--backend", "sim", "--fast", "--scene", "none"]
TRAIN = ["train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "-o", "p.npz"]
PICK = ["pick-place", "hebi-rrr", "--pick", "0.3", "0", "0.1", "--place", "0", "0.3", "0.1"]


@pytest.mark.parametrize("argv,option", [
    (["mirror", "hebi-rrr", *SIM, "--rate", "1e-300"], "--rate"),
    (["mirror", "hebi-rrr", *SIM, "--rate", "1e308"], "--rate"),
    (["mirror", "hebi-rrr", *SIM, "--rate", "0.001"], "--rate"),
    (["mirror", "hebi-rrr", *SIM, "--latency", "1e308"], "--latency"),
    (["mirror", "hebi-rrr", *SIM, "--latency", "11"], "--latency"),
    (["mirror", "hebi-rrr", *SIM, "--feedback-noise", "1e308"], "--feedback-noise"),
    (["mirror", "hebi-rrr", *SIM, "--tcp-noise", "1e308"], "--tcp-noise"),
    (["measure", "hebi-rrr", *SIM, "--latency", "1e308", "-o", "m.csv"], "--latency"),
    (TRAIN + ["--tolerance", "1e308"], "--tolerance"),
    (TRAIN + ["--tolerance", "101"], "--tolerance"),
    (["train", "hebi-rrr", "--goal", "1e308", "0", "0", "-o", "p.npz"], "--goal"),
    (PICK + ["--tolerance", "1e308"], "--tolerance"),
    (PICK + ["--approach", "1e308"], "--approach"),
    (PICK + ["--held-radius", "1e308"], "--held-radius"),
    (["pick-place", "hebi-rrr", "--pick", "1e308", "0", "0.1", "--place", "0", "0.3", "0.1"], "--pick"),
    (["execute", "p.npz", "--backend", "sim", "--goal", "0", "-1e308", "0"], "--goal"),
    (["identify", "hebi-rrr", "m.csv", "--zero-x", "1e308"], "--zero-x"),
    (["explain", "p.npz", "--zero-x", "-1e308"], "--zero-x"),
    (["demo", "--tolerance", "1e308"], "--tolerance"),
    (["demo", "--target", "1e308", "0", "0"], "--target"),
])
def test_odd_numbers_name_their_option(cli, tmp_path, monkeypatch, argv, option):
    monkeypatch.chdir(tmp_path)
    _, err = cli(*argv)
    assert f"argument {option}" in err and "expected" in err, err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("kw,needle", [({"latency_s": 1e308}, "latency_s must be 0..10"),
                                       ({"feedback_noise": float("inf")}, "feedback_noise must be 0..1"),
                                       ({"rate_hz": 1e308}, "rate_hz must be at most")])
def test_the_simulated_arm_refuses_odd_numbers(kw, needle):
    from armtwin.bridge import BridgeFault, SimBackend

    with pytest.raises(BridgeFault, match=needle):
        SimBackend(PS, None, **kw)


@pytest.mark.parametrize("rate", [1e-300, 1e308, float("nan")])
def test_mirror_refuses_a_rate_it_cannot_keep(make_twin, rate):
    from armtwin.bridge import BridgeFault, SimBackend, mirror

    b = SimBackend(PS, None, realtime=False)
    b.connect()
    with pytest.raises(BridgeFault, match="rate_hz must be 0.01..10000 Hz"):
        mirror(b, make_twin(PS, None), rate_hz=rate, duration_s=1.0)


def test_goal_states_refuses_an_overflowing_tolerance():
    import warnings

    from armtwin.errors import ArmtwinError
    from armtwin.rl import Grid, Table
    from armtwin.rl.transitions import goal_states

    grid = Grid.for_robot(PS, 4)
    table = Table(grid, collides=np.zeros(grid.n_states, bool), motion_up=np.zeros((grid.n_states, 3), bool),
                  tcp_fn=lambda: np.zeros((grid.n_states, 3), np.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # the overflow warning once printed here
        for tol in (1e308, 1e39, float("inf")):
            with pytest.raises(ArmtwinError, match="at most 100 m"):
                goal_states(table, (0.3, 0.0, 0.2), tol)
        with pytest.raises(ArmtwinError, match="implausible"):
            goal_states(table, (1e308, 0.0, 0.2), 0.1)


def test_long_lines_of_poses_and_tcp_files_are_one_short_line(tmp_path):
    from armtwin.bridge.measuring import stream_tcp_source
    from armtwin.errors import ArmtwinError
    from armtwin.workflows.measure_campaign import read_poses

    (tmp_path / "poses.csv").write_text("q1,q2,q3\n0.1,0.2,0.3\n" + "9" * 200_000 + ",0,0\n")
    from armtwin.urdf import load_robot

    with pytest.raises(ArmtwinError, match=r"poses.csv:3: expected 3 finite joint values \(joint1,joint2,joint3\); got "
                       r"'9+\.\.\. \(200004 characters\)'") as exc:
        read_poses(str(tmp_path / "poses.csv"), load_robot("hebi-rrr"))
    assert len(str(exc.value)) < 300
    (tmp_path / "tcp.csv").write_text("x,y,z\n" + "1" * 10_000 + ",0,0\n")
    with pytest.raises(ArmtwinError, match="TCP line 1 is longer than 4096 characters"):
        stream_tcp_source(str(tmp_path / "tcp.csv"))(np.zeros(3))
