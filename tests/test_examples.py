"""The scripts in examples/ run as their docstrings say: each answers --help, the twin example runs
to its end on both robots, and the stable-baselines3 example trains and evaluates on a tiny budget
(or, where stable-baselines3 is not installed, says so in one line and exits 2)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_there_are_examples():
    assert {p.name for p in EXAMPLES} >= {"sb3_reach.py", "twin_from_python.py"}


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_every_example_answers_help(script):
    out = _run(str(script), "--help")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage:") and "--" in out.stdout


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_the_twin_example_plans_to_the_goal(robot, tmp_path):
    png = tmp_path / "twin.png"
    out = _run(str(ROOT / "examples" / "twin_from_python.py"), "--robot", robot, "--png", str(png))
    assert out.returncode == 0, out.stderr
    assert "reached: True" in out.stdout and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_sb3_example_trains_and_evaluates_on_a_tiny_budget(tmp_path):
    model = tmp_path / "m.zip"
    out = _run(str(ROOT / "examples" / "sb3_reach.py"), "--steps", "256", "--episodes", "2", "--save", str(model))
    if importlib.util.find_spec("stable_baselines3") is None:
        assert out.returncode == 2 and out.stderr.strip() == (
            "error: stable-baselines3 is not installed; install it with: pip install stable-baselines3")
        return
    assert out.returncode == 0, out.stderr
    assert "success" in out.stdout and "(planner 1.00)" in out.stdout     # solvable starts: the planner always wins
    assert model.stat().st_size > 1000
    again = _run(str(ROOT / "examples" / "sb3_reach.py"), "--steps", "1", "--save", str(model))
    assert again.returncode != 0 and "exists" in again.stderr                # a model is never overwritten
