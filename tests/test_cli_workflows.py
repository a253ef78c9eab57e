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


def test_execute_rejects_a_file_without_policy_or_path(tmp_path):
    bad = tmp_path / "x.npz"
    np.savez(bad, other=np.zeros(3))
    assert main(["execute", str(bad), "--backend", "sim"]) == 2
