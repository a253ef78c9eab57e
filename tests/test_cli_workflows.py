"""Commands chained the way a user runs them: train -> run / explain / execute."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import main

GOAL = ("0.3", "0", "0.2")


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy") / "reach.npz"
    assert main(["train", "hebi-rrr", "--goal", *GOAL, "--bins", "16", "-o", str(out)]) == 0
    return out


def test_explain_a_trained_policy_reports_floating_point_deviations(policy, capsys):
    capsys.readouterr()
    assert main(["explain", str(policy), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n_samples"] >= 3
    assert res["lengths"] == {"l1": 0.086, "l2": 0.175, "l3": 0.26, "o1": 0.0425}
    # the twin's single-precision link states bound the deviation (the paper: 0.16-0.25 %)
    assert max(res["avg_dev_pct"].values()) < 1e-3


def test_execute_rolls_the_policy_out_on_the_simulated_arm(policy, capsys):
    capsys.readouterr()
    assert main(["execute", str(policy), "--backend", "sim", "--fast", "--tcp-noise", "0"]) == 0
    out = capsys.readouterr().out
    distance = float(out.split("distance to goal")[1].split("mm")[0])
    assert distance < 60.0          # the goal tolerance of train at 16 bins
    assert "error 0.0 mm" in out    # the simulated arm is the twin's own robot


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_train_and_explain_follow_the_robot_family(robot, tmp_path, capsys):
    """train's goal radius defaults to the robot family's task tolerance, the one Reach-v0 uses:
    on makeblock-rrp (a 7 cm linear stroke) a 3 cm radius let 'reached the goal' end 29 mm off;
    explain quoted robot 1's figures for both robots."""
    import gymnasium as gym

    from armtwin.rl.envs import ReachEnv
    from armtwin.urdf import load_params

    tasks = load_params(robot).family.tasks
    assert tasks is not None
    out = tmp_path / "reach.npz"
    assert main(["train", robot, "--goal", *map(str, tasks.goal), "--bins", "16", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    env = gym.make("armtwin/Reach-v0", robot=robot, bins=16)
    try:
        reach = env.unwrapped
        assert isinstance(reach, ReachEnv)
        assert summary["tolerance"] == reach.tolerance == tasks.tolerance
    finally:
        env.close()
    assert main(["run", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["reached"] and r["distance"] <= tasks.tolerance
    # explain compares with the paper's Table 1 row of the same robot (makeblock-rrp is robot 2)
    assert main(["explain", str(out), "--samples", "4"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("largest average deviation"))
    assert f"(paper, robot {1 if robot == 'hebi-rrr' else 2}:" in line


def test_execute_rejects_a_file_without_policy_or_path(tmp_path):
    bad = tmp_path / "x.npz"
    np.savez(bad, other=np.zeros(3))
    assert main(["execute", str(bad), "--backend", "sim"]) == 2


def test_nonlinear_identification_folds_joint_offsets_into_the_mapping(tmp_path, capsys):
    """Encoders off by a few hundredths of a radian: the nonlinear fit recovers the offsets and
    --write-params stores them as the parameter set's mapping offsets."""
    from armtwin.urdf import load_params

    ps = load_params("hebi-rrr")
    rng = np.random.default_rng(3)
    q_true = rng.uniform(ps.lower * 0.8, ps.upper * 0.8, size=(20, 3))
    dq = np.array([0.02, -0.03, 0.015])
    q_measured = q_true - dq                      # q_true = q_measured + offset
    tcp = ps.tcp(q_true)
    csv = tmp_path / "m.csv"
    csv.write_text("q1,q2,q3,x,y,z\n" + "\n".join(",".join(repr(float(v)) for v in (*q, *x))
                                                 for q, x in zip(q_measured, tcp)) + "\n")
    out = tmp_path / "fixed.toml"
    zero_x = float(ps.tcp(dq)[0])                 # the arm at its measured zero pose
    assert main(["identify", "hebi-rrr", str(csv), "--method", "nonlinear", "--zero-x", repr(zero_x),
                 "--write-params", str(out)]) == 0
    fixed = load_params(str(out))
    np.testing.assert_allclose(fixed.mapping_offset, dq, atol=1e-6)
    np.testing.assert_allclose(fixed.p, ps.p, atol=1e-6)
    assert "mapping.offset" in capsys.readouterr().out
