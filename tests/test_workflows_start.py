"""``execute`` and ``pick-place`` on an arm start wherever the arm stands (``--start`` places the
simulated arm off the grid), on both robots: the path is joined from there on a segment proven
free or planned through the twin's table, never a blind straight line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.urdf import load_robot

TASKS = {
    "hebi-rrr": ["--pick", "0.3", "-0.1", "0.1", "--place", "0.15", "0.3", "0.15"],
    "makeblock-rrp": ["--pick", "0.17", "0.05", "-0.09", "--place", "0.08", "0.12", "-0.07"],
}
GOALS = {"hebi-rrr": ["0.3", "0", "0.2"], "makeblock-rrp": ["0.15", "-0.06", "-0.1"]}


def _off_grid_start(robot, seed: int = 7) -> np.ndarray:
    """A free joint state (1 cm of clearance) from which the straight segment to home is NOT
    proven free: the arm must be led around something to reach the task's start."""
    from armtwin.rl.pickplace import segment_checker
    from armtwin.twin import Twin
    from armtwin.urdf import load_robot

    ps = load_robot(robot)
    rng = np.random.default_rng(seed)
    with Twin(ps, "default") as twin:
        seg = segment_checker(twin)
        while True:
            q = rng.uniform(ps.lower, ps.upper)
            if twin.clearance(q) > 0.01 and seg(q, ps.home):
                return q


def _q_args(q):
    return ["--start", *[f"{v:.6f}" for v in q]]


@pytest.mark.parametrize("robot", sorted(TASKS))
def test_pick_place_and_its_task_file_start_where_the_arm_stands(robot, tmp_path, capsys):
    start = _off_grid_start(robot)
    task = tmp_path / "task.npz"
    log = tmp_path / "run.csv"
    assert main(["pick-place", robot, *TASKS[robot], "--backend", "sim", "--fast", *_q_args(start), "--json",
                 "-o", str(task)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["ok"] and r["lead_in_points"] >= 2                 # planned around, not one straight segment
    assert r["pick_error_m"] < 0.002 and r["place_error_m"] < 0.002
    # the task file from another off-grid start: execute leads the arm in, logs every cycle from there
    other = _off_grid_start(robot, seed=8)
    assert main(["execute", str(task), "--backend", "sim", "--fast", *_q_args(other), "--log", str(log)]) == 0
    out = capsys.readouterr().out
    assert "joined it with" in out and "2 gripper actions" in out
    first = np.loadtxt(log, delimiter=",", skiprows=1, max_rows=1, usecols=range(0, 3))
    header = log.read_text().splitlines()[0].split(",")
    assert header[:3] == list(load_robot(robot).family.joint_names), header
    assert np.abs(first - other).max() < 0.01                   # the run began where the arm stood


@pytest.mark.parametrize("robot", sorted(TASKS))
def test_execute_rolls_a_policy_out_from_where_the_arm_stands(robot, tmp_path, capsys):
    policy = tmp_path / "reach.npz"
    assert main(["train", robot, "--goal", *GOALS[robot], "--bins", "16", "-o", str(policy)]) == 0
    capsys.readouterr()
    start = _off_grid_start(robot)
    assert main(["execute", str(policy), "--backend", "sim", "--fast", "--tcp-noise", "0", *_q_args(start)]) == 0
    out = capsys.readouterr().out
    assert float(out.split("distance to goal")[1].split("mm")[0]) < 60.0      # train's tolerance at 16 bins


def test_a_start_in_collision_is_one_error_naming_the_pair(tmp_path, capsys):
    assert main(["pick-place", "hebi-rrr", *TASKS["hebi-rrr"], "--backend", "sim", "--fast",
                 "--start", "0.489", "0.3", "-1.2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("armtwin: error: joint state [0.489, 0.3, -1.2] collides in the twin (")
    assert "link3-post" in err and err.count("\n") == 1


def test_start_places_only_the_simulated_arm(tmp_path, capsys):
    path = tmp_path / "p.npz"
    np.savez(path, path_q=np.zeros((2, 3)), robot="hebi-rrr")
    assert main(["execute", str(path), "--backend", "makeblock", "--start", "0", "0", "0"]) == 2
    assert "--start places the simulated arm (--backend sim)" in capsys.readouterr().err
