"""The explanation step (Table 1): lengths derived from poses sampled in the twin."""

from types import SimpleNamespace

import numpy as np
import pytest

from armtwin.identify import explain
from armtwin.urdf import load_params

# pip PyBullet keeps transforms in float32: derived lengths agree to that rounding.
FLOAT32_LEVEL_M = 1e-6


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_explain_on_twin_samples_is_at_floating_point_level(robot, make_twin, rng):
    ps = load_params(robot)
    twin = make_twin(ps)
    Q = rng.uniform(ps.lower, ps.upper, size=(10, 3))
    _, tcp = twin.check_batch(Q)
    zero_x = float(twin.tcp(np.zeros(3))[0])
    res = explain(ps, Q, tcp, zero_x=zero_x)
    assert res.n_samples + res.skipped == 10 and res.n_samples >= 8
    assert max(res.avg_dev_m.values()) < FLOAT32_LEVEL_M
    assert max(res.avg_dev_pct.values()) < 100 * FLOAT32_LEVEL_M / 0.04
    table = res.table().splitlines()
    assert table[1].split() == list(ps.family.param_names)
    assert table[2].startswith("Robot len.[m]") and table[3].startswith("Avg. dev.[m]")
    assert table[4].startswith("Avg. dev.[%]")
    assert [float(v) for v in table[2].split()[2:]] == pytest.approx(list(ps.p))


def test_explain_measures_the_deviation_of_a_wrong_model(rng):
    """Samples from a 'real' robot whose lengths differ: the table reports that difference."""
    ps = load_params("hebi-rrr")
    real = ps.p + np.array([0.002, -0.003, 0.004, -0.001])
    Q = rng.uniform(ps.lower, ps.upper, size=(10, 3))
    tcp = ps.family.fk(Q, real)
    res = explain(ps, Q, tcp, zero_x=float(ps.family.fk(np.zeros(3), real)[0]),
                  source="real arm")
    dev = np.array([res.avg_dev_m[k] for k in ps.family.param_names])
    assert np.allclose(dev, np.abs(real - ps.p), atol=1e-9)
    pct = np.array([res.avg_dev_pct[k] for k in ps.family.param_names])
    assert np.allclose(pct, 100 * np.abs(real - ps.p) / ps.p, rtol=1e-6)
    js = res.to_json()
    assert js["source"] == "real arm" and len(js["per_point"]) == res.n_samples
    assert np.allclose([js["fit"][k] for k in ps.family.param_names], real, atol=1e-9)


def test_policy_rollout_samples_feed_explain(make_twin):
    """Poses visited by a real planner's policy (armtwin.rl) give the Table 1 figures."""
    from armtwin.workflows.rollout import sample_policy_poses
    from armtwin.rl import grid as rl_grid, planners

    ps = load_params("hebi-rrr")
    grid = rl_grid.Grid.for_robot(ps, 5)
    next_state = grid.next_states()
    goal = int(grid.nearest(np.array([0.5, 0.5, -0.5])))
    outcome = np.where(next_state == goal, planners.SUCCESS, planners.NEUTRAL).astype(np.int8)
    plan = planners.shortest_path(next_state, outcome)
    pol = SimpleNamespace(params=ps, grid=grid, policy=plan.policy, next_state=next_state,
                          outcome=outcome, collides=np.zeros(grid.n_states, dtype=bool))
    Q = sample_policy_poses(pol, 10, seed=0)
    assert Q.shape == (10, 3) and len(np.unique(Q, axis=0)) == 10
    twin = make_twin(ps)
    _, tcp = twin.check_batch(Q)
    res = explain(ps, Q, tcp, zero_x=float(twin.tcp(np.zeros(3))[0]))
    assert max(res.avg_dev_m.values()) < FLOAT32_LEVEL_M


def test_plot_writes_png(tmp_path, rng):
    # matplotlib is in the test extra: when it is missing this test fails, it does not skip
    from armtwin.view.plots import plot_explain

    ps = load_params("makeblock-rrp")
    Q = rng.uniform(ps.lower, ps.upper, size=(6, 3))
    res = explain(ps, Q, ps.family.fk(Q, ps.p + 0.001))
    out = tmp_path / "res.png"
    plot_explain(res, ps, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
