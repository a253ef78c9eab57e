"""The online estimator (identify/online.py, identify/rls.py): pure numpy, no PyBullet."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from armtwin.errors import ArmtwinError
from armtwin.identify import (OnlineEstimator, RecursiveLeastSquares, chi2_threshold, equivalent_sigmas, identify,
                              regressor_for, suggest_poses, write_params)
from armtwin.urdf import load_params

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


def _truth(ps):
    """The true lengths: the family's demo deviation from the nominal set."""
    dev = ps.family.demo.deviation if ps.family.demo is not None else {}
    return ps.p + np.array([dev.get(k, 0.0) for k in ps.family.param_names])


def _data(ps, rng, n, sigma: float | np.ndarray = 0.001, p=None, repeat=()):
    """Poses within the limits (pose i+1 the same as pose i for i in ``repeat``: the arm stood
    still), their TCP with Gaussian noise of ``sigma``, and the zero pose's TCP_x."""
    reg = regressor_for(ps.family)
    p = _truth(ps) if p is None else p
    q = rng.uniform(ps.lower, ps.upper, size=(n, 3))
    for i in repeat:
        q[i + 1] = q[i]
    sig = np.broadcast_to(np.asarray(sigma, float), (n, 3)).copy()
    tcp = reg.tcp(q, p) + rng.normal(size=(n, 3)) * sig
    zero_x = float(reg.tcp(np.zeros(3), p)[0])
    return q, tcp, sig, zero_x


def _rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b)))


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("with_zero_x", [True, False])
@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
@example(seed=10962614)
def test_equals_batch_identify_after_every_sample(robot, with_zero_x, seed):
    """Estimate, condition number and residual RMS equal batch lstsq's (1e-9 relative) after
    every sample, the covariance to 1e-9 or the floating-point bound of inverting an information
    of condition number cond² (10 eps cond², the larger; seed 10962614 reaches cond 7220,
    1.3e-9 apart); batch refuses exactly where the estimator is not identifiable. Sigmas
    differ per pose and axis (so the zero-x row's weight, 1/mean(sigma_x), changes), and some
    poses repeat (rank deficient, then poses too alike)."""
    ps = load_params(robot)
    rng = np.random.default_rng(seed)
    q, tcp, sig, zero_x = _data(ps, rng, 14, sigma=rng.uniform(2e-4, 3e-3, size=(14, 3)), repeat=(0, 2))
    est = OnlineEstimator(regressor_for(ps.family), zero_x=zero_x if with_zero_x else None)
    compared = 0
    for k in range(len(q)):
        u = est.add(q[k], tcp[k], sig[k], t=0.1 * k)
        assert u.verdict in ("held", "accepted") and u.n_rejected == 0
        try:
            b = identify(ps.family, q[:k + 1], tcp[:k + 1], zero_x=zero_x if with_zero_x else None, sigma=sig[:k + 1])
        except ArmtwinError:
            assert not u.identifiable
            continue
        assert u.identifiable and u.p is not None and u.covariance is not None
        assert b.covariance is not None
        assert np.allclose(u.p, b.p, rtol=1e-9, atol=0)
        assert _rel(u.covariance, b.covariance) < max(1e-9, 10 * np.finfo(float).eps * u.condition_number ** 2)
        assert abs(u.condition_number - b.condition_number) <= 1e-9 * b.condition_number
        if b.residual_rms_m > 1e-9:
            assert abs(est.rls.residual_rms() - b.residual_rms_m) <= 1e-9 * b.residual_rms_m
        compared += 1
    assert compared >= len(q) - 4


def test_square_root_form_stays_exact_on_badly_scaled_long_runs():
    """3000 samples with standard errors from 1 um to 5 cm: still the batch answer to 1e-9, the
    covariance exactly symmetric and positive definite (a naive P update drifts here)."""
    ps = load_params("hebi-rrr")
    rng = np.random.default_rng(7)
    n = 3000
    sig = 10.0 ** rng.uniform(-6, np.log10(0.05), size=(n, 3))
    q, tcp, sig, zero_x = _data(ps, rng, n, sigma=sig)
    est = OnlineEstimator(regressor_for(ps.family), zero_x=zero_x, gate_sigmas=None)
    for k in range(n):
        est.add(q[k], tcp[k], sig[k], t=k)
    b = identify(ps.family, q, tcp, zero_x=zero_x, sigma=sig)
    cov = est.covariance
    assert est.p is not None and cov is not None and b.covariance is not None
    assert np.allclose(est.p, b.p, rtol=1e-9, atol=0)
    assert _rel(cov, b.covariance) < 1e-9
    assert np.array_equal(cov, cov.T) and np.linalg.eigvalsh(cov).min() > 0


@pytest.mark.parametrize("robot", ROBOTS)
def test_converges_within_three_standard_errors_of_the_truth(robot):
    ps = load_params(robot)
    rng = np.random.default_rng(11)
    q, tcp, sig, zero_x = _data(ps, rng, 150)
    est = OnlineEstimator(regressor_for(ps.family), zero_x=zero_x)
    for k in range(len(q)):
        est.add(q[k], tcp[k], sig[k], t=k)
    u = est.snapshot()
    assert u.p is not None and u.std is not None and u.identifiable
    z = np.abs(u.p - _truth(ps)) / u.std
    assert np.all(z < 3.0), z
    moved = np.abs(ps.p - _truth(ps)) > 0
    assert np.all(np.abs(u.p - ps.p)[moved] > 10 * u.std[moved])        # it left the nominal set


@pytest.mark.parametrize("robot", ROBOTS)
def test_glitches_are_rejected_counted_and_never_absorbed(robot):
    """Glitches during the warm-up (screened together) and after it (gated one by one) are all
    rejected; the estimate is then the batch answer of the other observations."""
    ps = load_params(robot)
    rng = np.random.default_rng(3)
    n = 120
    q, tcp, sig, zero_x = _data(ps, rng, n)
    glitch = np.zeros(n, bool)
    glitch[[0, 2, 5, 30, 31, 77]] = True
    d = rng.normal(size=(n, 3))
    tcp[glitch] += 0.02 * (d / np.linalg.norm(d, axis=1)[:, None])[glitch]     # 2 cm off, noise 1 mm
    est = OnlineEstimator(regressor_for(ps.family), zero_x=zero_x)
    rejected, verdicts = [], []
    for k in range(n):
        u = est.add(q[k], tcp[k], sig[k], t=float(k))
        rejected += u.rejected_t
        verdicts.append(u.verdict)
    assert sorted(rejected) == [float(k) for k in np.flatnonzero(glitch)]
    assert est.rls.n_rejected == glitch.sum() and est.rls.n_accepted == n - glitch.sum()
    assert [verdicts[k] for k in (30, 31, 77)] == ["outlier"] * 3                 # after the warm-up: at once
    assert "held" in verdicts[:6]
    b = identify(ps.family, q[~glitch], tcp[~glitch], zero_x=zero_x, sigma=sig[~glitch])
    assert est.p is not None and np.allclose(est.p, b.p, rtol=1e-9, atol=0)


@pytest.mark.parametrize("robot", ROBOTS)
def test_prior_gates_from_the_first_sample(robot):
    """With the nominal lengths as a prior (std 3 cm) there is an estimate from the first sample
    and a first-sample glitch is rejected at once; without a prior the estimate waits for full
    rank."""
    ps = load_params(robot)
    rng = np.random.default_rng(5)
    q, tcp, sig, _ = _data(ps, rng, 60)
    tcp[0] += [0.3, 0.0, 0.0]
    est = OnlineEstimator(regressor_for(ps.family), prior=ps.lengths, prior_std=0.03)
    first = est.add(q[0], tcp[0], sig[0], t=0.0)
    assert first.verdict == "outlier" and first.chi2 > first.threshold
    u = est.add(q[1], tcp[1], sig[1], t=1.0)
    assert u.verdict == "accepted" and u.p is not None                  # 3 rows + the prior: full rank
    for k in range(2, len(q)):
        est.add(q[k], tcp[k], sig[k], t=float(k))
    u = est.snapshot()
    assert u.p is not None and u.std is not None and np.all(np.abs(u.p - _truth(ps)) < 3 * u.std)
    bare = OnlineEstimator(regressor_for(ps.family))
    assert bare.add(q[1], tcp[1], sig[1], t=1.0).p is None              # 3 rows for 4 lengths


@pytest.mark.parametrize("robot", ROBOTS)
def test_drift_is_followed_with_forgetting_within_the_stated_lag(robot):
    """l3 grows by 1 mm per 10 s, sampled at 10 Hz: with forget=0.98 the estimate follows with a lag
    of forget/(1 - forget) samples (4.9 s) and stays within 3 standard errors of the lagged truth;
    without forgetting it falls ever further behind."""
    ps = load_params(robot)
    reg = regressor_for(ps.family)
    j = ps.family.param_names.index("l3")
    rng = np.random.default_rng(21)
    dt, n, rate, lam = 0.1, 1000, 0.001 / 10, 0.98
    est = OnlineEstimator(reg, forget=lam)
    still = OnlineEstimator(reg)
    t = np.arange(n) * dt
    got, std = np.full(n, np.nan), np.full(n, np.nan)
    for k in range(n):
        p = ps.p.copy()
        p[j] += rate * t[k]
        qk = rng.uniform(ps.lower, ps.upper)
        xyz = reg.tcp(qk, p) + rng.normal(0, 0.001, 3)
        u = est.add(qk, xyz, 0.001, t[k])
        still.add(qk, xyz, 0.001, t[k])
        if u.p is not None and u.std is not None:
            got[k], std[k] = u.p[j], u.std[j]
    steady = slice(n // 3, None)
    truth = ps.p[j] + rate * t
    lag = float(np.mean(truth[steady] - got[steady]) / rate)
    theory = lam / (1 - lam) * dt
    assert abs(lag - theory) < 0.2 * theory, (lag, theory)
    lagged = ps.p[j] + rate * (t[steady] - theory)
    assert np.all(np.abs(got[steady] - lagged) < 3 * std[steady])
    assert est.rls.n_rejected == 0
    p_still = still.p
    assert p_still is not None
    assert truth[-1] - p_still[j] > 5 * (truth[-1] - got[-1])          # no forgetting: ~t/2 behind


@pytest.mark.parametrize("robot", ROBOTS)
def test_next_pose_is_the_d_optimal_increment(robot):
    ps = load_params(robot)
    reg = regressor_for(ps.family)
    rng = np.random.default_rng(2)
    q, tcp, sig, zero_x = _data(ps, rng, 4, sigma=1.0)
    est = OnlineEstimator(reg, zero_x=zero_x)
    for k in range(len(q)):
        est.add(q[k], tcp[k], sig[k], t=float(k))
    cand = rng.uniform(ps.lower, ps.upper, size=(200, 3))
    nxt = est.next_pose(cand)
    info = est.rls.information
    brute = [np.linalg.slogdet(info + reg.Y(c).T @ reg.Y(c))[1] - np.linalg.slogdet(info)[1] for c in cand]
    assert nxt.index == int(np.argmax(brute))
    assert np.allclose(nxt.gains, brute, atol=1e-9)
    # the same pick as the campaign's greedy design given the same poses (unit weights)
    assert nxt.index == int(suggest_poses(ps.family, ps.p, cand, 1, given_q=q)[0])
    # rank deficient (one pose, no zero-x row): still a ranking, and the pick fills the gap
    thin = OnlineEstimator(reg)
    thin.add(q[0], tcp[0], 1.0)
    pick = thin.next_pose(cand)
    thin.add(cand[pick.index], reg.tcp(cand[pick.index], _truth(ps)), 1.0)
    assert thin.rls.rank == 4


@pytest.mark.parametrize("robot", ROBOTS)
def test_moved_enough_in_sigmas_and_millimetres(robot):
    ps = load_params(robot)
    rng = np.random.default_rng(9)
    q, tcp, sig, zero_x = _data(ps, rng, 100)
    est = OnlineEstimator(regressor_for(ps.family), zero_x=zero_x)
    configs = rng.uniform(ps.lower, ps.upper, size=(50, 3))
    early = est.moved(ps.lengths, configs)
    assert not early.moved and "no estimate" in early.reason
    for k in range(3):
        est.add(q[k], tcp[k], sig[k], t=float(k))
    held = est.moved(ps.lengths, configs)                                 # an estimate, but untested
    assert est.identifiable and not held.moved and "screening" in held.reason
    for k in range(3, len(q)):
        est.add(q[k], tcp[k], sig[k], t=float(k))
    far = est.moved(ps.lengths, configs)                                  # the twin's nominal set: 2.5 cm off
    assert far.moved and far.sigmas > 3 and far.tcp_effect_m > 0.01 and far.identifiable
    near = est.moved(_truth(ps), configs)                                 # the truth: within the noise
    assert not near.moved and near.sigmas < 3 and "sigmas" in near.reason
    tiny = est.moved(ps.lengths, configs, tcp_m=1.0)
    assert not tiny.moved and "TCP effect" in tiny.reason
    assert abs(far.tcp_effect_m - np.max(np.linalg.norm(
        regressor_for(ps.family).Y(configs) @ (np.asarray(est.p) - ps.p), axis=1))) < 1e-12


def test_any_named_parameters_and_rows_not_only_a_family():
    """RecursiveLeastSquares takes names and rows: a planar 2R chain's named origin components
    (``joint2.x``, ``joint2.z``, ``tcp.x``) identified from its affine TCP rows."""
    names = ("joint2.x", "joint2.z", "tcp.x")

    def rows(q):                                     # TCP (x, z) = R(q1) t2 + R(q1 + q2) t_tcp
        c1, s1, c12, s12 = np.cos(q[0]), np.sin(q[0]), np.cos(q[0] + q[1]), np.sin(q[0] + q[1])
        return np.array([[c1, s1, c12], [-s1, c1, -s12]])

    truth = np.array([0.2, 0.05, 0.15])
    rng = np.random.default_rng(4)
    rls = RecursiveLeastSquares(names)
    A, b = [], []
    u = rls.snapshot()
    for k in range(40):
        qk = rng.uniform(-2, 2, size=2)
        y = rows(qk) @ truth + rng.normal(0, 0.001, 2)
        u = rls.add(rows(qk), y, 0.001, t=float(k))
        A.append(rows(qk))
        b.append(y)
    ref = np.linalg.lstsq(np.vstack(A), np.concatenate(b), rcond=None)[0]
    assert u.parameters is not None and list(u.parameters) == list(names)
    assert u.p is not None and np.allclose(u.p, ref, rtol=1e-9, atol=0)


def test_gate_thresholds_are_normal_sigmas():
    assert chi2_threshold(3.0, 1) == pytest.approx(9.0, rel=1e-9)
    assert chi2_threshold(5.0, 3) == pytest.approx(31.81, abs=0.01)
    for df in (1, 3, 4):
        assert equivalent_sigmas(chi2_threshold(4.0, df), df) == pytest.approx(4.0, rel=1e-9)
    assert equivalent_sigmas(1e6, 4) == pytest.approx(1000.0)          # beyond double precision's tail


@pytest.mark.parametrize("kwargs, match", [
    ({"forget": 0.0}, "forgetting factor"), ({"forget": 1.5}, "forgetting factor"),
    ({"gate_sigmas": -1.0}, "outlier gate"), ({"warmup": 0}, "warmup"),
    ({"prior": [0.1, 0.2, 0.3, 0.04]}, "prior needs"), ({"prior_std": 0.01}, "prior_std given without"),
    ({"prior": [0.1, 0.2, 0.3, 0.04], "prior_std": 0.0}, "prior standard deviations"),
    ({"prior": {"l1": 0.1}, "prior_std": 0.01}, "prior lacks"),
])
def test_bad_options_are_one_clear_error(kwargs, match):
    with pytest.raises(ArmtwinError, match=match):
        OnlineEstimator(regressor_for(load_params("hebi-rrr").family), **kwargs)


@pytest.mark.parametrize("args, match", [
    (([0, 0, 0], [0.4, 0, 0.1], 0.0), "sigma must be finite and > 0"),
    (([0, 0, 0], [0.4, 0, 0.1], np.nan), "sigma must be finite and > 0"),
    (([0, 0, 0], [np.nan, 0, 0.1], 0.001), "measured TCP must be finite"),
    (([0, 0, 0], [0.4, 0.1], 0.001), "must have 3 values"),
    (([0, np.inf, 0], [0.4, 0, 0.1], 0.001), "joint state q must be finite"),
    (([0, 0, 0], [0.4, 0, 0.1], None), "needs its standard error"),
])
def test_bad_observations_are_one_clear_error(args, match):
    est = OnlineEstimator(regressor_for(load_params("hebi-rrr").family))
    with pytest.raises(ArmtwinError, match=match):
        est.add(*args)
    assert est.rls.n_accepted == 0


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_estimate_writes_a_parameter_set(robot, tmp_path):
    ps = load_params(robot)
    rng = np.random.default_rng(1)
    q, tcp, sig, zero_x = _data(ps, rng, 40)
    est = OnlineEstimator(regressor_for(ps.family), zero_x=zero_x)
    with pytest.raises(ArmtwinError, match="not identifiable yet"):
        est.to_identification()
    for k in range(len(q)):
        est.add(q[k], tcp[k], sig[k], t=float(k))
    res = est.to_identification(family=ps.family.name, robot=ps.name)
    assert res.method == "online" and res.n_points == 40 and res.covariance is not None
    out = tmp_path / "online.toml"
    write_params(ps, res.parameters, out, covariance=res.covariance)
    fitted = load_params(str(out))
    assert fitted.uncertainty is not None
    assert np.allclose(fitted.p, res.p, atol=1e-12)
    assert np.allclose(list(fitted.uncertainty.std.values()), list(res.std.values()), rtol=1e-6)
