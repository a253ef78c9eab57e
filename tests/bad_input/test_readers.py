"""Class 3 (readers): a folder, a device or a pipe given as a TOML, CSV, URDF or policy file is
named as such (it was "not found", and a FIFO blocked forever); a UTF-8 byte-order mark in a CSV
is accepted; the URDF library's own log lines never reach stderr."""

from __future__ import annotations

import os

import numpy as np
import pytest

from armtwin.urdf import load_robot

PS = load_robot("hebi-rrr")


@pytest.fixture
def inputs(tmp_path):
    q = np.random.default_rng(0).uniform(PS.lower, PS.upper, (12, 3))
    body = "".join(",".join(map(repr, map(float, [*a, *b]))) + "\n" for a, b in zip(q, PS.tcp(q)))
    (tmp_path / "m.csv").write_text("q1,q2,q3,x,y,z\n" + body)
    (tmp_path / "bom.csv").write_bytes(("\ufeffq1,q2,q3,x,y,z\n" + body).encode("utf-8"))
    (tmp_path / "dir.toml").mkdir()
    (tmp_path / "dir.csv").mkdir()
    (tmp_path / "dir.npz").mkdir()
    (tmp_path / "dir.urdf").mkdir()
    os.mkfifo(tmp_path / "fifo.toml")
    os.mkfifo(tmp_path / "fifo.csv")
    return tmp_path


def _cases(d):
    out = d / "out"
    return [
        (["fk", d / "dir.toml", "0", "0", "0"], "is a directory"),
        (["fk", d / "fifo.toml", "0", "0", "0"], "not a regular file"),
        (["fk", "/dev/null", "0", "0", "0"], "not a regular file"),
        (["check", "hebi-rrr", "--scene", d / "dir.toml"], "is a directory"),
        (["check", "hebi-rrr", "--scene", d / "fifo.toml"], "not a regular file"),
        (["identify", "hebi-rrr", d / "dir.csv"], "is a directory"),
        (["identify", "hebi-rrr", d / "fifo.csv"], "not a regular file"),
        (["identify", "hebi-rrr", "/dev/null"], "not a regular file"),
        (["identify", "hebi-rrr", d / "m.csv", "--urdf", d / "dir.urdf", "--write-urdf", out], "is a directory"),
        (["suggest-poses", "hebi-rrr", "-n", "2", "--given", d / "dir.csv"], "is a directory"),
        (["explain", d / "dir.npz"], "is a directory"),
        (["explain", "/dev/zero"], "not a regular file"),
        (["run", d / "dir.npz"], "is a directory"),
        (["execute", d / "dir.npz", "--backend", "sim"], "is a directory"),
        (["view", "hebi-rrr", "--policy", d / "dir.npz"], "is a directory"),
        (["measure", "hebi-rrr", "--backend", "sim", "--poses", d / "dir.csv", "-o", out], "is a directory"),
        (["measure", "hebi-rrr", "--backend", "sim", "--poses", d / "fifo.csv", "-o", out], "not a regular file"),
        (["measure", "hebi-rrr", "--backend", "sim", "--fast", "--scene", "none", "--poses", d / "m.csv",
          "--tcp", d / "dir.csv", "-o", out], "is a directory"),
        (["measure", "hebi-rrr", "--backend", "sim", "--poses", d / "m.csv", "-o", d / "dir.csv"],
         "is a directory"),
    ]


def test_folders_devices_and_pipes_are_named(cli, inputs):
    for argv, needle in _cases(inputs):
        _, err = cli(*argv)
        assert needle in err, (argv, err)
        assert "not found" not in err, (argv, err)


def test_a_byte_order_mark_is_accepted(cli, inputs):
    plain, _ = cli("identify", "hebi-rrr", inputs / "m.csv", "--json", status=0)
    bom, _ = cli("identify", "hebi-rrr", inputs / "bom.csv", "--json", status=0)
    assert plain.replace("m.csv", "X") == bom.replace("bom.csv", "X")
    poses = inputs / "poses.csv"
    poses.write_bytes("\ufeffq1,q2,q3\n0.1,0.2,0.3\n".encode("utf-8"))
    from armtwin.urdf import load_robot
    from armtwin.workflows.measure_campaign import read_poses

    assert read_poses(str(poses), load_robot("hebi-rrr")).tolist() == [[0.1, 0.2, 0.3]]


def test_the_urdf_librarys_log_lines_stay_off_stderr(cli, inputs):
    """yourdfpy logs its parse errors through :mod:`logging` (which prints to stderr when nothing
    is configured); the command line reports the problem itself, in one line."""
    broken = inputs / "broken.urdf"
    broken.write_text('<robot name="x"><link name="a"><joint></robot')
    _, err = cli("identify", "hebi-rrr", inputs / "m.csv", "--urdf", broken, "--write-urdf", inputs / "o.urdf")
    assert "Using different parsing approach" not in err
