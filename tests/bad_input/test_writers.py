"""Class 3 (round two): writers that race or clobber.

Two ``train`` (or ``identify --write-params``) into one new output once both succeeded, the second
silently replacing the first; ``pick-place ROBOT.toml -o ROBOT.toml --force`` overwrote its input,
``-o t.npz --render t.npz`` and ``--write-urdf dirlink/fit --write-params real/fit`` wrote two
outputs to one file; a policy written at the table cache's own path was later replaced by the
cache; ``execute task.npz --log old.csv --force`` appended; ``measure`` resumed a file whose header
had other columns. New outputs are now created exclusively, outputs are compared with every input
and with each other by the file they resolve to, and no output goes into the cache."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write, check_output_path, forget_outputs
from armtwin.urdf import load_robot

PS = load_robot("hebi-rrr")
THEIRS = "the other run's result\n"


def _measurements(folder, n=12):
    q = np.random.default_rng(0).uniform(PS.lower, PS.upper, (n, 3))
    path = folder / "m.csv"
    path.write_text("q1,q2,q3,x,y,z\n" + "".join(",".join(map(repr, map(float, [*a, *b]))) + "\n" for a, b in zip(q, PS.tcp(q))))
    return path


# --- exclusive creation ---------------------------------------------------------------------------
@pytest.mark.parametrize("appears", ["file", "symlink", "hard link", "dangling symlink"])
def test_a_new_output_that_appears_meanwhile_is_not_replaced(tmp_path, appears):
    forget_outputs()
    out = tmp_path / "out.toml"
    check_output_path(out)                                    # free when the command started
    other = tmp_path / "other.txt"
    other.write_text(THEIRS)
    if appears == "file":
        out.write_text(THEIRS)
    elif appears == "symlink":
        out.symlink_to(other)
    elif appears == "hard link":
        os.link(other, out)
    else:
        out.symlink_to(tmp_path / "nowhere")
    with pytest.raises(ArmtwinError, match="appeared while this command ran"):
        atomic_write(out, "mine\n")
    assert other.read_text() == THEIRS and os.path.lexists(out)
    if appears != "dangling symlink":
        assert out.read_text() == THEIRS
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.txt", "out.toml"]    # no temporary file left


def test_force_and_unchecked_writes_replace(tmp_path):
    forget_outputs()
    out = tmp_path / "out.toml"
    check_output_path(out)
    out.write_text(THEIRS)
    check_output_path(out, force=True)                        # --force: replacing is allowed
    atomic_write(out, "mine\n")
    assert out.read_text() == "mine\n"
    atomic_write(out, "again\n")                              # a library write that checked nothing replaces
    assert out.read_text() == "again\n"


def test_a_file_system_without_hard_links_still_creates_exclusively(tmp_path, monkeypatch):
    import errno

    def no_links(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    forget_outputs()
    monkeypatch.setattr(os, "link", no_links)
    out = tmp_path / "out.toml"
    check_output_path(out)
    atomic_write(out, "mine\n")
    assert out.read_text() == "mine\n"
    check_output_path(tmp_path / "b.toml")
    (tmp_path / "b.toml").write_text(THEIRS)
    with pytest.raises(ArmtwinError, match="appeared"):
        atomic_write(tmp_path / "b.toml", "mine\n")
    assert (tmp_path / "b.toml").read_text() == THEIRS


@pytest.mark.parametrize("command", ["identify", "train"])
def test_the_second_of_two_runs_into_one_new_output_fails(cli, tmp_path, monkeypatch, command):
    """The other run finishes while this one works (deterministically: its file appears in the
    middle of this run); this run then refuses instead of replacing it."""
    out = tmp_path / ("fit.toml" if command == "identify" else "p.npz")
    if command == "identify":
        import armtwin.identify as module

        name = "identify"
        argv = ["identify", "hebi-rrr", _measurements(tmp_path), "--write-params", out]
    else:
        import armtwin.rl.uncertainty as module

        name = "fill_tables"
        argv = ["train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "--bins", "8", "--tolerance", "0.15", "-o", out,
                "--no-cache"]
    real, once = getattr(module, name), []

    def meanwhile(*a, **kw):
        if not once:
            once.append(out.write_text(THEIRS))
        return real(*a, **kw)

    monkeypatch.setattr(module, name, meanwhile)
    _, err = cli(*argv)
    assert "appeared while this command ran" in err and out.read_text() == THEIRS
    out.unlink()
    cli(*argv, status=0)                                      # free again: the run writes it
    assert out.read_bytes() != THEIRS.encode()


def test_two_train_processes_race_for_one_output(tmp_path, child_env):
    out = tmp_path / "p.npz"
    argv = [sys.executable, "-m", "armtwin", "train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "--bins", "10",
            "--tolerance", "0.15", "-o", str(out), "--no-cache"]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env)
             for _ in range(2)]
    results = [(p.wait(timeout=120), p.communicate()[1]) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    err = next(e for code, e in results if code == 2)
    assert "appeared while this command ran" in err or "exists; refusing to overwrite it" in err
    from armtwin.rl import load_policy

    assert load_policy(out).ps.name == "hebi-rrr"          # the winner's file, whole


# --- outputs against inputs and each other ---------------------------------------------------------
@pytest.fixture
def inputs(tmp_path):
    (tmp_path / "r.toml").write_text(PS.to_toml())
    (tmp_path / "s.toml").write_text('[[obstacle]]\nshape = "sphere"\nradius = 0.03\nposition = [0.2, -0.3, 0.3]\n')
    _measurements(tmp_path)
    (tmp_path / "real").mkdir()
    (tmp_path / "dirlink").symlink_to(tmp_path / "real")
    os.link(tmp_path / "r.toml", tmp_path / "hard.toml")
    (tmp_path / "soft.toml").symlink_to(tmp_path / "r.toml")
    return tmp_path


PICK = ["--pick", "0.3", "0", "0.1", "--place", "0", "0.3", "0.1", "--bins", "8"]


def _clobbering(d):
    return [
        (["pick-place", d / "r.toml", *PICK, "-o", d / "r.toml", "--force"], "is one of this command's inputs"),
        (["pick-place", "hebi-rrr", "--scene", d / "s.toml", *PICK, "-o", d / "s.toml", "--force"],
         "is one of this command's inputs"),
        (["pick-place", d / "r.toml", *PICK, "-o", d / "hard.toml", "--force"], "is one of this command's inputs"),
        (["pick-place", d / "r.toml", *PICK, "-o", d / "dirlink" / ".." / "r.toml", "--force"],
         "is one of this command's inputs"),
        (["pick-place", "hebi-rrr", *PICK, "-o", d / "t.npz", "--render", d / "t.npz"], "name the same file"),
        (["pick-place", "hebi-rrr", *PICK, "-o", d / "real" / "t.npz", "--render", d / "dirlink" / "t.npz", "--force"],
         "name the same file"),
        (["identify", "hebi-rrr", d / "m.csv", "--write-urdf", d / "dirlink" / "fit", "--write-params",
          d / "real" / "fit"], "name the same file"),
        (["identify", "hebi-rrr", d / "m.csv", "--write-urdf", d / "fit", "--write-params", d / "fit", "--force"],
         "name the same file"),
        (["identify", d / "soft.toml", d / "m.csv", "--write-params", d / "hard.toml", "--force"],
         "is one of this command's inputs"),
        (["train", d / "soft.toml", "--goal", "0.3", "0.0", "0.2", "-o", d / "dirlink" / ".." / "hard.toml", "--force"],
         "is one of this command's inputs"),
        (["urdf", d / "r.toml", "-o", d / "soft.toml", "--force"], "is one of this command's inputs"),
    ]


def test_outputs_are_compared_by_the_file_they_resolve_to(cli, inputs):
    before = {p.name: p.read_bytes() for p in inputs.iterdir() if p.is_file()}
    for argv, needle in _clobbering(inputs):
        _, err = cli(*argv)
        assert needle in err, (argv, err)
    assert {p.name: p.read_bytes() for p in inputs.iterdir() if p.is_file()} == before
    assert list((inputs / "real").iterdir()) == []


def test_no_output_goes_into_the_table_cache(cli, tmp_path, monkeypatch):
    """A policy at the cache entry's own path was later replaced by the cache's table."""
    from armtwin.rl.cache import default_cache_dir

    cache = default_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    (tmp_path / "cachelink").symlink_to(cache)
    train = ["train", "hebi-rrr", "--goal", "0.3", "0.0", "0.2", "--bins", "8", "--tolerance", "0.15"]
    for out in (cache / "table-0123456789abcdef0123456789abcdef01234567.npz", cache / "mine.npz",
                tmp_path / "cachelink" / "p.npz"):
        _, err = cli(*train, "-o", out, "--force")
        assert "armtwin's own folder (the table cache)" in err and not out.exists()
    _, err = cli("urdf", "hebi-rrr", "-o", cache / "x.urdf")
    assert "table cache" in err
    cli(*train, "-o", tmp_path / "p.npz", status=0)       # anywhere else is fine


# --- logs -------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def task(tmp_path_factory):
    from armtwin.cli import main

    from armtwin.rl.envs.defaults import FAMILY_DEFAULTS

    d = tmp_path_factory.mktemp("task")
    t = FAMILY_DEFAULTS["rrr"]
    assert main(["pick-place", "hebi-rrr", "--pick", *map(str, t["pick"]), "--place", *map(str, t["place"]),
                 "--bins", "12", "--no-cache", "-o", str(d / "task.npz")]) == 0
    np.savez(d / "path.npz", path_q=np.linspace([0, 0, 0], [0.3, 0.2, 0.1], 10), robot="hebi-rrr")
    return d


@pytest.mark.parametrize("kind", ["task.npz", "path.npz"])
@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_execute_log_force_starts_afresh(cli, task, tmp_path, kind, suffix):
    log = tmp_path / ("old" + suffix)
    log.write_text("q1,q2,q3,x,y,z,t,seq,valid,age,collision,flags\n0,0,0,0,0,0,0,1,1,0,0,old-run\n")
    argv = ["execute", task / kind, "--backend", "sim", "--fast", "--scene", "none", "--log", log]
    _, err = cli(*argv)
    assert "exists; refusing to overwrite it" in err
    cli(*argv, "--force", status=0)
    text = log.read_text()
    assert "old-run" not in text and len(text.splitlines()) > 3


def test_one_run_per_log(tmp_path):
    from armtwin.bridge.log import SampleLog

    path = tmp_path / "run.csv"
    with SampleLog(path) as first:
        first.put({"joint1": 1.0, "flags": []})
        for truncate in (False, True):
            with pytest.raises(ArmtwinError, match="being written by another run"):
                SampleLog(path, truncate=truncate)
    rows = path.read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("1.0,")       # the first run's row survived the --force try


# --- measure resuming a file of other columns -------------------------------------------------------
POSES = "q1,q2,q3\n0.1,0.2,-0.03\n0.5,0.5,-0.05\n"


@pytest.mark.parametrize("content,needle", [
    ("q1,q2,q3,x,y,z,sx,sy,sz\n0.1,0.2,0.3,0.1,0.1,0.1,0.001,0.001,0.001\n", "its header is"),
    ("q1,q2,q3,x,y,z\n0.1,0.2,0.3,0.1,0.1,0.1\n", "its header is"),
    ("q1,q2,q3,x,y,z,t,note\n0.1,0.2,0.3,0.1,0.1,0.1,1.0,a\n", "its header is"),
    ("q1,q2,q3,y,x,z,t\n0.1,0.2,0.3,0.1,0.1,0.1,1.0\n", "its header is"),
    ("q1,q2,q3,x,y,z,t\n0.1,0.2,0.3,0.1,0.1,0.1\n", "has 6 cells; expected 7"),
    ("q1,q2,q3,x,y,z,t\n0.1,0.2,0.3,0.1,0.1,0.1,1.0,9\n", "has 8 cells; expected 7"),
])
def test_measure_resumes_only_a_file_of_its_own_columns(cli, tmp_path, content, needle):
    from armtwin.bridge import FirmwareEmulator

    out = tmp_path / "m.csv"
    out.write_text(content)
    (tmp_path / "poses.csv").write_text(POSES)
    emu = FirmwareEmulator(watchdog_ms=0).start()
    try:
        _, err = cli("measure", "makeblock-rrp", "--backend", "makeblock", "--port", emu.port, "--scene", "none",
                     "--poses", tmp_path / "poses.csv", "--tcp", "-", "-o", out)
    finally:
        emu.stop()
    assert needle in err and out.read_text() == content
    assert "MOVE" not in [m.verb for m in emu.received]            # refused before the arm moved


def test_measure_still_resumes_its_own_file(cli, tmp_path):
    out = tmp_path / "m.csv"
    (tmp_path / "poses.csv").write_text(POSES)
    argv = ["measure", "makeblock-rrp", "--backend", "sim", "--fast", "--seed", "1", "--scene", "none", "--poses",
            tmp_path / "poses.csv", "-o", out]
    cli(*argv, status=0)
    first = out.read_text()
    shutil.copy(out, tmp_path / "copy.csv")
    out.write_text("\n".join(first.splitlines()[:2]) + "\n")        # one row done
    cli(*argv, status=0)
    assert len(out.read_text().splitlines()) == 3
