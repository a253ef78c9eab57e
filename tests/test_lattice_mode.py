"""The lattice mode (issue 22, section 2): ``train`` plans on the lattice where the table does not
fit (or with ``--planner lattice``), writes a schema-checked path file, and ``run``, ``execute``,
``explain``, the view's planner and ``pick-place`` use it — on both built-in robots."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _npz import edited_npz

from armtwin.cli import main
from armtwin.rl.ik import IK_TOLERANCE_M

ROBOTS = ("hebi-rrr", "makeblock-rrp")
GOALS = {"hebi-rrr": ("0.1", "0.3", "0.25"), "makeblock-rrp": ("0.17", "0.05", "-0.09")}
#: a free start whose straight segment onto the path's start (home) is blocked: run joins it on the lattice
OFF = {"hebi-rrr": ("-1.9", "1.4", "2.1"), "makeblock-rrp": ("-0.66", "-1.68", "-0.04")}


def _json(capsys):
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    out = {}
    for robot in ROBOTS:
        path = tmp_path_factory.mktemp("lattice") / f"{robot}.npz"
        assert main(["train", robot, "--goal", *GOALS[robot], "--planner", "lattice", "-o", str(path)]) == 0
        out[robot] = path
    return out


@pytest.mark.parametrize("robot", ROBOTS)
def test_train_on_the_lattice_then_run_ends_exactly_at_the_goal(robot, paths, capsys):
    capsys.readouterr()
    assert main(["run", str(paths[robot]), "--json"]) == 0
    r = _json(capsys)
    assert r["mode"] == "lattice" and r["reached"] and r["exact"] and not r["collided"]
    assert np.linalg.norm(np.array(r["final_tcp"]) - np.array(GOALS[robot], dtype=float)) <= IK_TOLERANCE_M
    assert r["lead_in_points"] == 0


@pytest.mark.parametrize("robot", ROBOTS)
def test_run_from_another_start_joins_the_path_on_the_lattice(robot, paths, capsys):
    capsys.readouterr()
    assert main(["run", str(paths[robot]), "--start", *OFF[robot], "--json"]) == 0
    r = _json(capsys)
    assert r["reached"] and not r["collided"] and r["lead_in_points"] >= 1
    np.testing.assert_allclose(r["path"][0], np.array(OFF[robot], dtype=float))


def test_the_table_that_does_not_fit_switches_to_the_lattice_and_says_why(tmp_path, capsys):
    out = tmp_path / "big.npz"
    assert main(["train", "hebi-rrr", "--goal", *GOALS["hebi-rrr"], "--bins", "400", "-o", str(out), "--json"]) == 0
    s = _json(capsys)
    assert s["mode"] == "lattice" and "does not fit" in s["reason"] and "64,000,000" in s["reason"]
    assert s["expanded"] >= 1 and s["goal_tcp_error_m"] <= IK_TOLERANCE_M
    # a table planner asked for that grid is the size error, naming the way out
    assert main(["train", "hebi-rrr", "--goal", *GOALS["hebi-rrr"], "--bins", "400", "--planner", "shortest", "-o",
                 str(tmp_path / "no.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--planner lattice" in err and not (tmp_path / "no.npz").exists()


def test_the_lattice_plan_is_deterministic(paths, tmp_path):
    again = tmp_path / "again.npz"
    assert main(["train", "hebi-rrr", "--goal", *GOALS["hebi-rrr"], "--planner", "lattice", "-o", str(again)]) == 0
    with np.load(paths["hebi-rrr"]) as a, np.load(again) as b:
        assert np.array_equal(a["path_q"], b["path_q"]) and np.array_equal(a["states"], b["states"])


@pytest.mark.parametrize("argv, words", [
    (["--max-expansions", "3"], ["stopped at max_expansions=3", "3 states expanded", "--max-expansions"]),
    (["--timeout", "1e-9"], ["stopped at the timeout", "--timeout"]),
])
def test_a_search_limit_is_one_line_and_nothing_written(argv, words, tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["train", "hebi-rrr", "--goal", *GOALS["hebi-rrr"], "--planner", "lattice", *argv, "-o",
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("armtwin: error: lattice search") and err.count("\n") == 1
    assert all(w in err for w in words), err
    assert not out.exists()


def test_lattice_options_on_a_table_plan_are_an_error(tmp_path, capsys):
    assert main(["train", "hebi-rrr", "--goal", *GOALS["hebi-rrr"], "--max-expansions", "10", "-o",
                 str(tmp_path / "p.npz")]) == 2
    assert "--max-expansions applies to the lattice search" in capsys.readouterr().err


@pytest.mark.parametrize("change, words", [
    ({"path_q": "last+"}, "the last waypoint's TCP"),
    ({"path_q": "first+"}, "path_q does not start at start"),
    ({"extra": np.zeros(1)}, "unknown entries extra"),
    ({"states": None}, "missing entries states"),
    ({"scene": "other"}, "scene"),
    ({"bins": np.array([24, 24], dtype=np.int64)}, "bins holds int64 of shape (2,)"),
])
def test_a_damaged_path_file_is_one_error(change, words, paths, tmp_path, capsys):
    with np.load(paths["hebi-rrr"]) as z:
        data = {k: z[k] for k in z.files}
    for key, value in change.items():
        if value is None:
            del data[key]
            continue
        if isinstance(value, str) and key == "path_q":
            P = data["path_q"].copy()
            P[-1 if value == "last+" else 0, 1] += 0.01
            value = P
        elif isinstance(value, str):                  # another scene than the hash pins
            d = json.loads(str(data["scene"]))
            d["obstacles"] = d["obstacles"][:-1]
            value = np.array(json.dumps(d))
        data[key] = value
    bad = edited_npz(data, tmp_path / "bad.npz")
    capsys.readouterr()
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"armtwin: error: {bad}") and err.count("\n") == 1 and words in err, err


@pytest.mark.parametrize("robot", ROBOTS)
def test_execute_joins_the_path_file_on_the_simulated_arm(robot, paths, capsys):
    capsys.readouterr()
    assert main(["execute", str(paths[robot]), "--backend", "sim", "--fast", "--start", *OFF[robot], "--json"]) == 0
    r = _json(capsys)
    assert r["ok"] and r["path_points"] > 2
    assert r["goal_distance_m"] < 0.005          # the sim arm's TCP measurement noise (1 mm per axis)


def test_explain_and_the_view_read_a_path_file(paths, capsys):
    from armtwin.cli.view import policy_planner

    capsys.readouterr()
    assert main(["explain", str(paths["hebi-rrr"]), "--json"]) == 0
    res = _json(capsys)
    assert res["n_samples"] >= 3 and max(res["avg_dev_pct"].values()) < 1e-3
    planner, goal, tolerance, scene = policy_planner(str(paths["hebi-rrr"]), None, None)
    path_q, path_tcp, risk = planner(np.array([float(v) for v in OFF["hebi-rrr"]]))
    assert np.linalg.norm(path_tcp[-1] - goal) <= IK_TOLERANCE_M and risk is None and len(path_q) == len(path_tcp)


@pytest.mark.parametrize("robot, pick, place", [
    ("hebi-rrr", ("0.30", "-0.12", "0.06"), ("0.10", "0.32", "0.10")),
    ("makeblock-rrp", ("0.15", "-0.06", "-0.10"), ("0.08", "0.12", "-0.07")),
])
def test_pick_place_with_lattice_legs(robot, pick, place, tmp_path, capsys):
    task = tmp_path / "task.npz"
    assert main(["pick-place", robot, "--pick", *pick, "--place", *place, "--planner", "lattice", "--backend", "sim",
                 "--fast", "-o", str(task), "--json"]) == 0
    r = _json(capsys)
    assert r["ok"] and r["planner"] == "lattice" and r["pick_error_m"] < 0.002 and r["place_error_m"] < 0.002
    assert main(["execute", str(task), "--backend", "sim", "--fast"]) == 0
