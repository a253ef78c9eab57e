"""Class 2 (measurements): two ``measure`` runs on one file once both reported "wrote 12 rows" and
one run's rows were lost; a ``# family: rrr`` comment counted as a measured row on resume; a
different pose list of the same length was silently continued."""

from __future__ import annotations

import csv
import io
import os
import subprocess
import sys

import numpy as np
import pytest

from armtwin.urdf import load_robot

PS = load_robot("hebi-rrr")
POSES = np.array([[0.1, 0.2, 0.3], [0.5, 0.5, -0.5], [-0.5, 1.0, 0.5], [1.0, 0.3, 0.2]])
HEADER = "q1,q2,q3,x,y,z,t\n"


def _row(q):
    return ",".join(map(repr, map(float, [*q, *PS.tcp(np.asarray(q)), 1.0]))) + "\n"


def _measure_argv(folder, out, poses=POSES):
    pfile = folder / "poses.csv"
    pfile.write_text("q1,q2,q3\n" + "".join(",".join(map(repr, map(float, p))) + "\n" for p in poses))
    return ["measure", "hebi-rrr", "--backend", "sim", "--fast", "--seed", "1", "--scene", "none",
            "--poses", pfile, "-o", out]


def test_a_second_run_is_told_who_holds_the_file(cli, tmp_path):
    out = tmp_path / "m.csv"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, sys, time\nf = open(sys.argv[1], 'a')\n"
         "fcntl.flock(f, fcntl.LOCK_EX)\nprint('locked', flush=True)\ntime.sleep(60)\n", str(out)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        _, err = cli(*_measure_argv(tmp_path, out))
        assert f"is being written by process {holder.pid}" in err and "one run per file" in err
        assert out.read_text() == ""                       # nothing moved, nothing written
    finally:
        holder.kill()
        holder.wait()
    cli(*_measure_argv(tmp_path, out), status=0)           # free again: the run goes through
    assert len(out.read_text().splitlines()) == 1 + len(POSES)


def test_the_lock_is_held_for_the_whole_run(tmp_path):
    from armtwin.bridge.measuring import MeasurementFile

    out = tmp_path / "m.csv"
    with MeasurementFile(out, PS.joint_names) as mf:
        assert mf.done == 0 and out.read_text() == "joint1,joint2,joint3,x,y,z,t\n"   # the robot's joint names
        with pytest.raises(Exception, match="is being written by another process"):
            MeasurementFile(out, PS.joint_names)
        mf.append([*POSES[0], 0.1, 0.2, 0.3, 1.0])
    with MeasurementFile(out, PS.joint_names) as mf:      # released on close
        assert mf.done == 1


def test_comment_lines_are_not_rows(cli, tmp_path):
    out = tmp_path / "m.csv"
    out.write_text("# family: rrr\n# measured by hand\n" + HEADER + _row(POSES[0]) + "# a note\n" + _row(POSES[1])
                   + "\n")
    cli(*_measure_argv(tmp_path, out), status=0)
    text = out.read_text()
    rows = list(csv.reader(io.StringIO(text)))
    data = [r for r in rows if r and not r[0].startswith("#") and r[0] != "q1"]
    assert len(data) == 4
    q = np.array([[float(v) for v in r[:3]] for r in data])
    assert np.allclose(q, POSES, atol=0.01)               # pose 3 and 4 measured, none skipped
    from armtwin.identify import read_measurements

    assert read_measurements(str(out), PS.family).q.shape == (4, 3)


def test_resume_checks_the_rows_are_the_first_poses(cli, tmp_path):
    out = tmp_path / "m.csv"
    out.write_text(HEADER + _row(POSES[0]) + _row(POSES[1]))
    other = POSES.copy()
    other[1] = [-1.0, 0.0, 1.0]                           # same length, another second pose
    before = out.read_text()
    _, err = cli(*_measure_argv(tmp_path, out, other))
    assert "row 2 was measured at q=(0.5000, 0.5000, -0.5000) but pose 2 of the list is (-1.0000" in err
    _, err = cli(*_measure_argv(tmp_path, out, POSES[:1]))
    assert "already holds 2 rows but the pose list has 1" in err
    assert out.read_text() == before
    out.write_text(HEADER + _row(POSES[0]) + "0.5,0.5")      # an incomplete last row
    _, err = cli(*_measure_argv(tmp_path, out))
    assert "the last row is incomplete" in err


def test_a_measurement_file_that_is_not_one(cli, tmp_path):
    out = tmp_path / "m.csv"
    out.write_text("a,b,c\n1,2,3\n")
    _, err = cli(*_measure_argv(tmp_path, out))
    assert "its header is 'a,b,c'" in err
    out.write_bytes(b"\xff\xfe bad")
    _, err = cli(*_measure_argv(tmp_path, out))
    assert "not UTF-8" in err
    os.unlink(out)
    out.write_bytes(("\ufeff" + HEADER + _row(POSES[0])).encode())      # a byte-order mark is fine
    cli(*_measure_argv(tmp_path, out), status=0)
    assert len(out.read_text(encoding="utf-8-sig").splitlines()) == 5


@pytest.mark.parametrize("robot,seed", [("hebi-rrr", 3), ("makeblock-rrp", 4)])
def test_a_fit_that_makes_no_valid_set_is_named_as_the_fit(cli, tmp_path, robot, seed):
    """Three noisy poses with joints 2 and 3 nearly still: the fit's standard error (hebi-rrr) or
    a length (makeblock-rrp) is implausible. The message once blamed the built-in robot."""
    ps = load_robot(robot)
    rng = np.random.default_rng(seed)
    q = rng.uniform(ps.lower, ps.upper, (3, 3))
    q[:, 1:] *= 0.05
    tcp = ps.tcp(q) + rng.normal(0, 0.004, (3, 3))
    (tmp_path / "m.csv").write_text("q1,q2,q3,x,y,z\n" + "".join(",".join(map(repr, map(float, [*a, *b]))) + "\n"
                                                            for a, b in zip(q, tcp)))
    _, err = cli("identify", robot, tmp_path / "m.csv", "--write-params", tmp_path / "out.toml")
    assert f"the identified lengths of {robot} make no valid parameter set" in err and "more poses" in err
    assert "built-in robot" not in err and not (tmp_path / "out.toml").exists()
