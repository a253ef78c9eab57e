"""``armtwin train --samples / --robust / --seed / --workers``, the policy file's collision
probabilities, and where the view and ``explain`` read them. In this process (``--workers 1``)
but for one LocalCluster run; tests/test_cli_cluster.py runs ``--scheduler``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.rl import Grid, load_policy
from armtwin.rl.uncertainty import collision_probabilities
from armtwin.urdf import load_robot

STD = ["--set", "uncertainty.std.l2=0.003", "--set", "uncertainty.std.l3=0.003"]
TRAIN = ["train", "hebi-rrr", "--goal", "0.3", "0", "0.2", "--bins", "14", "--no-cache"]


def _train(tmp_path, name, *extra, capsys) -> tuple:
    out = tmp_path / name
    assert main([*TRAIN, *extra, "-o", str(out), "--json"]) == 0
    summary: dict = json.loads(capsys.readouterr().out)
    return out, summary


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    """A policy trained with 4 sampled twins in this process, and its summary."""
    import contextlib
    import io

    folder = tmp_path_factory.mktemp("sampled")
    out = folder / "robust.npz"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([*TRAIN, *STD, "--samples", "4", "--seed", "3", "--workers", "1", "-o", str(out), "--json"]) == 0
    return out, json.loads(buf.getvalue())


def test_the_policy_file_holds_the_probabilities_of_the_api(sampled):
    out, summary = sampled
    pf = load_policy(out)
    assert pf.uncertainty == {"samples": 4, "seed": 3, "robust": 0.0}
    assert pf.collision_probability is not None and pf.motion_collision_probability is not None
    assert pf.collision_probability.dtype == np.float32 and pf.motion_collision_probability.shape == (14 ** 3, 6)
    ps = load_robot("hebi-rrr", [STD[1], STD[3]])
    api = collision_probabilities(ps, "default", Grid.for_robot(ps, 14), 4, seed=3)
    np.testing.assert_array_equal(pf.collision_probability, api.state)
    np.testing.assert_array_equal(pf.motion_collision_probability, api.motion)
    assert summary["samples"] == 4 and summary["uncertain_states"] == int(api.uncertain().sum()) > 0
    assert pf.ps.uncertainty is not None and pf.ps.uncertainty.std["l2"] == 0.003     # the set travels along


def test_the_robust_plan_never_enters_what_some_sampled_twin_collides_in(sampled):
    pf = load_policy(sampled[0])
    assert pf.collision_probability is not None and pf.motion_collision_probability is not None
    S = pf.grid.n_states
    reach = np.flatnonzero(pf.value > 0)
    a = pf.policy[reach].astype(np.int64)
    nxt = pf.next_state[reach, a]
    assert np.all(pf.collision_probability[nxt] == 0) and np.all(pf.motion_collision_probability[reach, a] == 0)
    assert not pf.goal_mask[pf.collision_probability > 0].any()
    assert S > len(reach) > 0


def test_without_samples_nothing_changes(tmp_path, capsys, sampled):
    plain, summary = _train(tmp_path, "plain.npz", capsys=capsys)
    pf, robust = load_policy(plain), load_policy(sampled[0])
    assert pf.collision_probability is None and pf.uncertainty is None
    assert "samples" not in summary and "workers" not in summary
    np.testing.assert_array_equal(pf.collides, robust.collides)            # the same nominal table
    np.testing.assert_array_equal(pf.motion_collides, robust.motion_collides)
    assert (robust.value > 0).sum() < (pf.value > 0).sum()                 # the robust plan reaches less
    # a set's [uncertainty] alone leaves the table and the plan as they were
    again, _ = _train(tmp_path, "again.npz", *STD, capsys=capsys)
    np.testing.assert_array_equal(load_policy(again).policy, pf.policy)


def test_a_loose_threshold_plans_the_nominal_policy(tmp_path, capsys):
    out, summary = _train(tmp_path, "loose.npz", *STD, "--samples", "2", "--robust", "1", "--workers", "1",
                          capsys=capsys)
    plain, _ = _train(tmp_path, "plain.npz", capsys=capsys)
    assert summary["avoided_states"] == 0
    np.testing.assert_array_equal(load_policy(out).policy, load_policy(plain).policy)
    assert load_policy(out).uncertainty == {"samples": 2, "seed": 0, "robust": 1.0}


def test_two_local_workers_write_the_serial_file(tmp_path, capsys, sampled):
    """... and say nothing about ports when Dask's usual dashboard port 8787 is taken (another
    cluster, a notebook): the local cluster serves no dashboard and puts its HTTP server on a
    free port (it used to warn 'Port 8787 is already in use')."""
    import socket
    import warnings

    blocker = socket.socket()
    try:
        blocker.bind(("", 8787))
        blocker.listen()
    except OSError:          # already taken by something else: the same situation
        pass
    try:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            out, summary = _train(tmp_path, "two.npz", *STD, "--samples", "4", "--seed", "3", "--workers", "2",
                                  capsys=capsys)
    finally:
        blocker.close()
    assert not [w for w in seen if "in use" in str(w.message)], [str(w.message) for w in seen]
    assert summary["workers"] == 2
    a, b = load_policy(out), load_policy(sampled[0])
    for name in ("collision_probability", "motion_collision_probability", "policy", "value", "collides"):
        x, y = getattr(a, name), getattr(b, name)
        assert x is not None and y is not None
        np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.mark.parametrize("extra, words", [
    (["--robust", "0.1"], "--robust works on sampled twins; expected --samples K"),
    (["--seed", "1"], "--seed works on sampled twins"),
    (["--samples", "2"], "has no [uncertainty]"),
    ([*STD, "--samples", "0"], "argument --samples"),
    ([*STD, "--samples", "10001"], "--samples must be at most 10000"),
    ([*STD, "--samples", "2", "--robust", "1.5"], "argument --robust"),
    ([*STD, "--samples", "2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with argument"),
    ([*STD, "--samples", "2", "--scheduler", "127.0.0.1:8786"], "expected a Dask scheduler address tcp://HOST:PORT"),
    ([*STD, "--samples", "2", "--workers", "0"], "argument --workers"),
])
def test_bad_uncertainty_options_are_one_error_and_nothing_written(tmp_path, capsys, extra, words):
    out = tmp_path / "p.npz"
    assert main([*TRAIN, *extra, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("armtwin: error:") and err.count("\n") == 1 and words in err, err
    assert not out.exists()


def test_a_goal_every_sampled_twin_may_collide_at_is_one_error(tmp_path, capsys):
    """Next to the table, with l2 and l3 known to 1 cm: free nominally, uncertain in the samples."""
    argv = ["train", "hebi-rrr", "--goal", "-0.025", "-0.188", "0.019", "--tolerance", "0.01", "--no-cache",
            "--set", "uncertainty.std.l2=0.01", "--set", "uncertainty.std.l3=0.01"]
    assert main([*argv, "-o", str(tmp_path / "nominal.npz")]) == 0
    capsys.readouterr()
    out = tmp_path / "robust.npz"
    assert main([*argv, "--samples", "4", "--workers", "1", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--robust 0: all" in err and "collide in more than 0 of the 4 sampled twins" in err
    assert not out.exists()


def test_a_missing_dask_names_the_extra(tmp_path):
    out = tmp_path / "p.npz"
    code = ("import sys\nsys.modules['distributed'] = None\nfrom armtwin.cli import main\n"
            f"sys.exit(main({[*TRAIN, *STD, '--samples', '2', '--workers', '2', '-o', str(out)]!r}))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "install it with: pip install 'armtwin[cluster]'" in proc.stderr
    assert not out.exists()


def test_the_view_colours_the_plan_by_its_risk(sampled):
    from armtwin.cli.view import policy_planner
    from armtwin.workflows.risk import plan_risk

    pf = load_policy(sampled[0])
    risk = plan_risk(pf)
    assert risk is not None and risk.shape == (pf.grid.n_states,)
    assert pf.collision_probability is not None
    assert np.all(risk >= pf.collision_probability) and risk.max() > 0
    planner, *_ = policy_planner(str(sampled[0]), pf.ps, None)
    path_q, _, path_risk = planner(np.array([0.0, 0.4, 0.0]))
    assert path_risk is not None
    np.testing.assert_array_equal(path_risk, risk[pf.grid.nearest(path_q)])


def test_explain_counts_uncertain_path_states(sampled, capsys):
    assert main(["explain", str(sampled[0]), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["uncertain_path_states"]
    b, a = r["before"], r["after"]
    assert b["samples"] == 16 and b["states"] > 0 and b["std_m"]["l2"] == 0.003
    assert a["states"] == b["states"] and a["uncertain"] == 0 and max(a["std_m"].values()) < 1e-6
    assert main(["explain", str(sampled[0])]) == 0
    assert "uncertain path states (collide in some of 16 twins" in capsys.readouterr().out
