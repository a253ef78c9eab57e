"""Calibration in the cluttered default scenes, on both robots, from the command line:
suggest-poses -> measure (planned between poses) -> identify; explain's and identify's warnings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.urdf import load_params

#: a true arm 1 cm longer than the nominal set, and the all-zero pose's TCP_x it then has
TRUE = {"hebi-rrr": ("l3=0.27", 0.445), "makeblock-rrp": ("l3=0.083", 0.223)}


@pytest.fixture(scope="module", params=sorted(TRUE))
def campaign(request, tmp_path_factory):
    robot = request.param
    folder = tmp_path_factory.mktemp(robot)
    poses, meas = folder / "poses.csv", folder / "meas.csv"
    assert main(["suggest-poses", robot, "-n", "6", "-o", str(poses)]) == 0
    assert main(["measure", robot, "--backend", "sim", "--fast", "--true-set", TRUE[robot][0], "--seed", "1",
                 "--poses", str(poses), "-o", str(meas)]) == 0
    return robot, folder, poses, meas


def test_suggested_poses_are_reachable_and_measure_plans_around_the_obstacles(campaign, make_twin):
    from armtwin.rl.pickplace import segment_checker
    from armtwin.twin import load_scene
    from armtwin.workflows.measure_campaign import read_poses

    robot, _, poses_csv, meas = campaign
    ps = load_params(robot)
    poses = read_poses(str(poses_csv), ps)
    twin = make_twin(ps, load_scene("default", family=ps.family.name))
    assert not twin.check_batch(poses)[0].any()
    # the straight joint line between some consecutive poses (from home) collides: measure
    # must have planned around it (the safety layer aborts a command the twin sees colliding)
    legs = np.vstack([ps.home, poses])
    seg = segment_checker(twin)
    assert any(seg(a, b) for a, b in zip(legs, legs[1:]))
    rows = np.loadtxt(meas, delimiter=",", skiprows=1)
    assert rows.shape == (6, 7)
    assert np.abs(rows[:, :3] - poses).max() < 0.01


def test_the_measurements_identify_the_true_arm(campaign, capsys):
    robot, _, _, meas = campaign
    capsys.readouterr()
    assert main(["identify", robot, str(meas), "--zero-x", str(TRUE[robot][1]), "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)["parameters"]
    true = load_params(robot, [TRUE[robot][0]]).lengths
    for k, v in true.items():
        assert abs(fit[k] - v) < 0.003, k


def test_explain_warns_when_zero_x_contradicts_the_poses(campaign, capsys):
    robot, folder, _, meas = campaign
    policy = folder / "policy.npz"
    goal = {"hebi-rrr": ["0.3", "0", "0.2"], "makeblock-rrp": ["0.15", "-0.06", "-0.1"]}[robot]
    assert main(["train", robot, "--goal", *goal, "--bins", "12", "--tolerance", "0.05", "-o", str(policy)]) == 0
    right = TRUE[robot][1]
    capsys.readouterr()
    assert main(["explain", str(policy), "--measurements", str(meas), "--zero-x", str(right), "--json"]) == 0
    ok = capsys.readouterr()
    assert "disagrees" not in ok.err and not any("disagrees" in w for w in json.loads(ok.out)["warnings"])
    assert main(["explain", str(policy), "--measurements", str(meas), "--zero-x", str(right + 0.01)]) == 0
    bad = capsys.readouterr()
    assert "armtwin: warning: --zero-x" in bad.err and "disagrees with the poses" in bad.err
    assert "lstsq fit [m]" in bad.out


def test_identify_warns_on_an_exact_fit(campaign, tmp_path, capsys):
    robot, _, _, meas = campaign
    lines = meas.read_text().splitlines()
    two = tmp_path / "two.csv"
    two.write_text("\n".join(lines[:3]) + "\n")
    capsys.readouterr()
    code = main(["identify", robot, str(two), "--zero-x", str(TRUE[robot][1]), "--method", "nonlinear"])
    err = capsys.readouterr().err
    if robot == "hebi-rrr":        # 7 equations, 4 lengths + 3 joint offsets
        assert code == 0 and "7 equations of distinct poses for 7 unknowns" in err and "no standard errors" in err
    else:                          # the rrp linear axis' offset is held: 7 equations, 6 unknowns
        assert "equations for" not in err
