"""``armtwin demo`` as a new user runs it: the real default demo of both robots, end to end, and
targets checked before anything is filled."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armtwin.cli import main


def _armtwin(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "armtwin", *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_the_default_demo_corrects_the_twin(robot, tmp_path):
    proc = _armtwin("demo", "--robot", robot, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "armtwin-demo"
    r = json.loads((out / "report.json").read_text())
    before, after = np.array(r["tcp_error_before_m"]), np.array(r["tcp_error_after_m"])
    assert len(before) == len(after) == 4 == len(r["targets"])
    # the twin starts centimetres off, ends within the measurement noise's reach
    assert before.min() > 0.01 and after.max() < 0.005 and after.max() * 4 < before.min()
    for k, true in r["true"].items():
        assert abs(r["identified"][k] - true) < 0.0015, k
    assert r["robot"] == r["identification"]["robot"] == robot       # the arm measured, not its family
    # identification shrinks the path states that collide in some twins drawn from the uncertainty
    u = r["uncertain_path_states"]
    assert u["after"]["uncertain"] == 0 < u["before"]["uncertain"] and u["before"]["states"] > 50
    assert "uncertain path states" in proc.stdout
    # the printed table: one row per target, the files line names report.json
    rows = [ln for ln in proc.stdout.splitlines() if ln[:1].isdigit() and ln.rstrip().endswith("mm")]
    assert len(rows) == 4
    assert proc.stdout.strip().splitlines()[-1].startswith("files:") and "report.json" in proc.stdout
    # the zero pose is measured where it is, not at the nearest grid state
    first = np.loadtxt(out / "measurements.csv", delimiter=",", skiprows=1, max_rows=1)
    assert np.abs(first[:3]).max() < 0.003
    # the corrected set and URDF carry a corrected name and the identified lengths
    from armtwin.urdf import load_robot

    corrected = load_robot(str(out / "twin-corrected.toml"))
    assert corrected.name == f"{robot}-corrected"
    assert f'name="{robot}-corrected"' in (out / "twin-corrected.urdf").read_text()
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    if robot == "makeblock-rrp":   # the README quotes this run's worst errors
        assert (f"its worst error goes from {1000 * before.max():.1f} mm to {1000 * after.max():.1f} mm"
                in " ".join(readme.split()))
    if robot == "hebi-rrr":        # the README shows this run's table, line by line
        shown = readme.split("```\nlength", 1)[1].split("```", 1)[0]
        printed = {ln.rstrip() for ln in proc.stdout.splitlines()}
        for line in ("length" + shown).splitlines():
            assert not line.strip() or line.rstrip() in printed, line


@pytest.mark.parametrize("robot, target, words", [
    ("makeblock-rrp", ["0.12", "0.10", "-0.06"], ["target 1", "on obstacle 'block'"]),      # the old default 4
    ("makeblock-rrp", ["0.12", "0.09", "-0.09"], ["target 1", "inside obstacle 'block'"]),
    ("makeblock-rrp", ["0.5", "0", "-0.06"], ["target 1", "out of reach"]),
    ("hebi-rrr", ["0.27", "0.12", "0.1"], ["target 1", "inside obstacle 'post'"]),
    ("hebi-rrr", ["0.3", "0.1", "0.2"], ["target 1", "only in collision", "'post'"]),
])
def test_a_bad_target_is_one_error_naming_it_and_the_obstacle(robot, target, words, tmp_path, capsys):
    assert main(["demo", "--robot", robot, "--target", *target, "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("armtwin: error:") and err.count("\n") == 1
    for w in words:
        assert w in err, err
    assert not (tmp_path / "d" / "report.json").exists()
