"""Class 2 (clobbered data) and class 3 (outputs that cannot be written): every writer checks its
output before any work, refuses an existing file unless ``--force`` and refuses one of its own
inputs even with ``--force``; an unwritable output (a folder, a device, a read-only folder, a
full stdout) is one line and exit 2."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from armtwin.urdf import load_robot

PS = load_robot("hebi-rrr")
PRECIOUS = "precious earlier results\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A policy, a joint path, a robot TOML, a scene TOML and measurements, made once."""
    from armtwin.cli import main

    d = tmp_path_factory.mktemp("inputs")
    assert main(["train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "--bins", "8", "--tolerance", "0.15",
                 "-o", str(d / "p.npz"), "--no-cache"]) == 0
    np.savez(d / "path.npz", path_q=np.linspace([0, 0, 0], [0.3, 0.2, 0.1], 5), robot="hebi-rrr")
    (d / "r.toml").write_text(PS.to_toml())
    (d / "s.toml").write_text('[[obstacle]]\nshape = "sphere"\nradius = 0.03\nposition = [0.2, -0.3, 0.3]\n')
    q = np.random.default_rng(0).uniform(PS.lower, PS.upper, (12, 3))
    (d / "m.csv").write_text("q1,q2,q3,x,y,z\n" + "".join(
        ",".join(map(repr, map(float, [*a, *b]))) + "\n" for a, b in zip(q, PS.tcp(q))))
    (d / "poses.csv").write_text("q1,q2,q3\n0.1,0.2,0.3\n0.5,0.5,-0.5\n")
    return d


def _writers(f, out):
    """(argv writing to ``out``) for every command that writes a file."""
    sim = ["--backend", "sim", "--fast", "--scene", "none"]
    return {
        "urdf": ["urdf", "hebi-rrr", "-o", out],
        "render": ["render", "hebi-rrr", "-o", out, "--size", "32x24"],
        "train": ["train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "--bins", "8", "--tolerance", "0.15",
                  "-o", out, "--no-cache"],
        "run": ["run", f / "p.npz", "--render", out],
        "pick-place": ["pick-place", "hebi-rrr", "--pick", "0.3", "0", "0.1", "--place", "0", "0.3", "0.1",
                       "--bins", "8", "--render", out],
        "explain": ["explain", f / "p.npz", "--plot", out],
        "mirror": ["mirror", "hebi-rrr", *sim, "--duration", "0.05", "--quiet", "--log", out],
        "execute": ["execute", f / "path.npz", *sim, "--log", out],
        "identify-urdf": ["identify", "hebi-rrr", f / "m.csv", "--write-urdf", out],
        "identify-params": ["identify", "hebi-rrr", f / "m.csv", "--write-params", out],
        "suggest-poses": ["suggest-poses", "hebi-rrr", "-n", "2", "--bins", "4", "-o", out],
    }


WRITERS = list(_writers(__import__("pathlib").Path("."), "x"))
SUFFIX = {"render": ".png", "run": ".gif", "pick-place": ".gif", "explain": ".png", "mirror": ".csv",
          "execute": ".jsonl", "suggest-poses": ".csv", "train": ".npz", "identify-params": ".toml"}


@pytest.mark.parametrize("writer", WRITERS)
def test_an_existing_output_is_kept_unless_force(cli, files, tmp_path, writer):
    out = tmp_path / ("out" + SUFFIX.get(writer, ".urdf"))
    out.write_text(PRECIOUS)
    _, err = cli(*_writers(files, out)[writer])
    assert "exists; refusing to overwrite it" in err and "--force" in err
    assert out.read_text() == PRECIOUS
    assert [p.name for p in tmp_path.iterdir()] == [out.name]          # no temporary file left


@pytest.mark.parametrize("writer", ["urdf", "render", "mirror", "execute", "suggest-poses", "identify-params"])
def test_force_overwrites(cli, files, tmp_path, writer):
    out = tmp_path / ("out" + SUFFIX.get(writer, ".urdf"))
    out.write_text(PRECIOUS)
    cli(*_writers(files, out)[writer], "--force", status=0)
    assert out.read_bytes() != PRECIOUS.encode() and out.stat().st_size > 0
    if writer in ("mirror", "execute"):
        assert PRECIOUS not in out.read_text()                           # a log started afresh


def test_an_input_is_never_overwritten_even_with_force(cli, files, tmp_path):
    for name in ("p.npz", "r.toml", "s.toml", "m.csv", "poses.csv", "path.npz"):
        shutil.copy(files / name, tmp_path / name)
    f = tmp_path
    urdf = f / "in.urdf"
    urdf.write_text(PS.urdf())
    robot_as_log = f / "robot.csv"                     # a TOML named .csv: a valid robot and a log name
    robot_as_log.write_text(PS.to_toml())
    (f / "sched.json").write_text('{"address": "tcp://127.0.0.1:1"}')      # a Dask scheduler file
    path_as_log = f / "path.jsonl"
    with open(path_as_log, "wb") as fh:
        np.savez(fh, path_q=np.zeros((2, 3)), robot="hebi-rrr")
    cases = [
        ["run", f / "p.npz", "--render", f / "p.npz"],
        ["train", f / "r.toml", "--goal", "0.3", "0.0", "0.2", "-o", f / "r.toml"],
        ["train", "hebi-rrr", "--scene", f / "s.toml", "--goal", "0.3", "0.0", "0.2", "-o", f / "s.toml"],
        ["train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "--samples", "2", "--scheduler", f / "sched.json",
         "-o", f / "sched.json"],
        ["urdf", f / "r.toml", "-o", f / "r.toml"],
        ["render", "hebi-rrr", "--scene", f / "s.toml", "-o", f / "s.toml"],
        ["explain", f / "p.npz", "--plot", f / "p.npz"],
        ["explain", f / "p.npz", "--measurements", f / "m.csv", "--zero-x", "0.4", "--plot", f / "m.csv"],
        ["identify", f / "r.toml", f / "m.csv", "--write-params", f / "r.toml"],
        ["identify", "hebi-rrr", f / "m.csv", "--write-params", f / "m.csv"],
        ["identify", "hebi-rrr", f / "m.csv", "--urdf", urdf, "--write-urdf", urdf],
        ["suggest-poses", "hebi-rrr", "-n", "2", "--given", f / "m.csv", "-o", f / "m.csv"],
        ["measure", "hebi-rrr", "--backend", "sim", "--poses", f / "poses.csv", "-o", f / "poses.csv"],
        ["mirror", robot_as_log, "--backend", "sim", "--log", robot_as_log],
        ["execute", path_as_log, "--backend", "sim", "--log", path_as_log],
        ["pick-place", f / "r.toml", "--pick", "0.3", "0", "0.1", "--place", "0", "0.3", "0.1",
         "--render", f / "r.toml"],
    ]
    before = {p.name: p.read_bytes() for p in f.iterdir()}
    for argv in cases:
        _, err = cli(*argv, "--force") if argv[0] != "measure" else cli(*argv)
        assert "is one of this command's inputs" in err, argv
    assert {p.name: p.read_bytes() for p in f.iterdir()} == before


def test_demo_out_folder_with_results_needs_force(cli, tmp_path):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "report.json").write_text(PRECIOUS)
    _, err = cli("demo", "--out", out)
    assert "already holds files" in err and "--force" in err
    assert (out / "report.json").read_text() == PRECIOUS
    (tmp_path / "afile").write_text(PRECIOUS)
    _, err = cli("demo", "--out", tmp_path / "afile")
    assert "is a file" in err


@pytest.mark.parametrize("make,needle", [
    (lambda d: d, "is a directory"),
    (lambda d: d / "missing" / "x.urdf", "does not exist"),
    (lambda d: (d / "f").write_text("") or d / "f" / "x.urdf", "is not a folder"),
    (lambda d: "/dev/null", "not a regular file"),
    (lambda d: "", "path is empty"),
])
def test_an_output_that_cannot_be_a_file(cli, tmp_path, make, needle):
    _, err = cli("urdf", "hebi-rrr", "-o", make(tmp_path), "--force")
    assert needle in err
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")


def test_an_output_in_a_read_only_folder(tmp_path, cli, child_env):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    argv = ["urdf", "hebi-rrr", "-o", str(ro / "x.urdf")]
    try:
        if os.geteuid() != 0:
            _, err = cli(*argv)
        else:
            # root ignores file modes: drop the capabilities that let it, for one subprocess
            if shutil.which("setpriv") is None:
                pytest.skip("running as root without setpriv: cannot make a folder read-only")
            proc = subprocess.run(["setpriv", "--bounding-set=-dac_override,-dac_read_search", sys.executable,
                                   "-m", "armtwin", *argv], capture_output=True, text=True, env=child_env)
            assert proc.returncode == 2, proc.stderr
            err = proc.stderr
        assert err.count("\n") == 1 and "is not writable" in err and "Traceback" not in err
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("argv", [
    ["urdf", "hebi-rrr"],
    ["fk", "hebi-rrr", "0.1", "0.2", "0.3", "--json"],
])
def test_a_full_stdout_is_one_line_and_exit_2(argv, child_env):
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "armtwin", *argv], stdout=full, stderr=subprocess.PIPE,
                              text=True, env=child_env)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == ("armtwin: error: cannot write standard output: No space left on device; "
                           "expected room on the device and a writable destination\n")


def test_identify_json_to_a_full_stdout(files, tmp_path, monkeypatch, capsys):
    """In-process: the same handling when the stream itself raises (ENOSPC on write)."""
    import errno

    from armtwin.cli import main

    class Full:
        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

        def flush(self):
            pass

    monkeypatch.setattr(sys, "stdout", Full())
    assert main(["identify", "hebi-rrr", str(files / "m.csv"), "--json"]) == 2
    err = capsys.readouterr().err.splitlines()[-1]        # after the warning that the noise-free fit is exact
    assert err.startswith("armtwin: error: cannot write standard output: No space left on device")


def test_atomic_write_leaves_no_temporary_file_when_interrupted(tmp_path, monkeypatch):
    from armtwin.io import atomic_write

    out = tmp_path / "out.urdf"
    out.write_text(PRECIOUS)

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write(out, "new text")
    assert out.read_text() == PRECIOUS and [p.name for p in tmp_path.iterdir()] == ["out.urdf"]
