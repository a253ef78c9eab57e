"""The foundation commands: urdf, fk, check, render, and one-line errors (exit 2)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from armtwin.cli import main


def run(*argv):
    """The real console entry point in a subprocess: exit code, stdout, stderr."""
    p = subprocess.run([sys.executable, "-m", "armtwin", *argv], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def test_help_lists_the_commands():
    code, out, _ = run("--help")
    assert code == 0
    for cmd in ("urdf", "fk", "check", "render"):
        assert cmd in out


def test_fk_reproduces_table_2a_p1(capsys):
    assert main(["fk", "hebi-rrr", "1.06", "0.59", "-0.88", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for got, want in zip(out["tcp_symbolic_m"], (0.229, 0.324, 0.109)):
        assert abs(got - want) < 1.5e-3
    assert out["max_abs_difference_m"] < 1e-7
    assert main(["fk", "hebi-rrr", "1.06", "0.59", "-0.88"]) == 0
    text = capsys.readouterr().out
    assert "symbolic" in text and "twin" in text and "0.229964" in text


def test_urdf_to_stdout_passes_check_urdf(tmp_path):
    code, out, err = run("urdf", "makeblock-rrp", "--set", "l3=0.08")
    assert code == 0 and err == ""
    path = tmp_path / "m.urdf"
    path.write_text(out)
    assert 'xyz="0.08 0 0"' in out
    exe = shutil.which("check_urdf")
    assert exe
    assert subprocess.run([exe, str(path)], capture_output=True).returncode == 0


def test_urdf_to_file_is_written(tmp_path, capsys):
    target = tmp_path / "h.urdf"
    assert main(["urdf", "hebi-rrr", "-o", str(target)]) == 0
    assert target.read_text().startswith("<?xml")


def test_check_passes_for_both_robots(capsys):
    for robot in ("hebi-rrr", "makeblock-rrp"):
        assert main(["check", robot, "--samples", "300"]) == 0
        out = capsys.readouterr().out
        assert "check passed" in out and "[FAIL]" not in out


def test_render_writes_a_png(tmp_path, capsys):
    from PIL import Image

    target = tmp_path / "twin.png"
    assert main(["render", "hebi-rrr", "--q", "0.3", "0.4", "-0.5", "-o", str(target), "--size", "200x150"]) == 0
    with Image.open(target) as img:
        assert img.size == (200, 150)


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["fk", "ur5", "0", "0", "0"], "unknown robot 'ur5'"),
        (["fk", "hebi-rrr", "--set", "l3=abc", "0", "0", "0"], "--set l3=abc: expected a number"),
        (["fk", "hebi-rrr", "--set", "l3", "0", "0", "0"], "NAME=VALUE"),
        (["fk", "hebi-rrr", "3", "0", "0"], "joint 1 = 3 rad is outside hebi-rrr's limits"),
        (["fk", "hebi-rrr", "0", "0"], "must be 3 numbers (base to tip)"),
        (["fk", "hebi-rrr"], "required"),
        (["fk", "hebi-rrr", "0", "x", "0"], "or one file (or '-') of joint states"),
        (["fk", "hebi-rrr", "0", "nan", "0"], "finite"),
        (["render", "hebi-rrr", "-o", "x.png", "--size", "big"], "WIDTHxHEIGHT"),
        (["check", "hebi-rrr", "--scene", "missing.toml"], "scene file missing.toml not found"),
        (["urdf", "hebi-rrr", "-o", "/nonexistent/dir/x.urdf"], "does not exist"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_user_errors_are_one_line_and_exit_2(argv, fragment):
    code, out, err = run(*argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("armtwin: error: ") and fragment in lines[0]
    assert "Traceback" not in err


def test_malformed_parameter_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nfamily = "rrr"\n[lengths]\nl1 = 0.1\n')
    code, _, err = run("fk", str(bad), "0", "0", "0")
    assert code == 2 and err.count("\n") == 1 and str(bad) in err
