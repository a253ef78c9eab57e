"""The sim backend's tracker (noise, glitches, drift) feeding the online estimator through the
time-stamp matcher: convergence, glitches rejected and counted, drift followed (virtual clock)."""
from __future__ import annotations

import numpy as np
import pytest

from armtwin.bridge import BridgeFault, SimBackend, SimTracker, TcpMatcher, parse_drift
from armtwin.errors import ArmtwinError
from armtwin.identify import OnlineEstimator, regressor_for
from armtwin.urdf import load_robot

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


def _true_set(ps):
    dev = ps.family.demo.deviation if ps.family.demo is not None else {}
    return ps.with_lengths({k: ps.lengths[k] + v for k, v in dev.items()}, name=f"{ps.name}-true")


def _operate(sim, tracker, matcher, est, seconds, rng, hold_s=0.5):
    """The arm goes to a random joint target every ``hold_s``; joints read at 100 Hz, the
    tracker polled every cycle; every matched sample goes to the estimator."""
    ps = sim.true_ps
    updates = []
    n = int(round(seconds / 0.01))
    for k in range(n):
        if k % int(round(hold_s / 0.01)) == 0:
            sim.write(rng.uniform(ps.lower, ps.upper))
        sim.sleep(0.01)
        js = sim.read()
        matched = matcher.add_joints(js.t, js.q, js.valid)
        for s in tracker.poll():
            matched += matcher.add_tcp(s)
        for m in matched:
            updates.append(est.add(m.q, m.tcp, m.sigma, m.t))
    return updates


@pytest.mark.parametrize("robot", ROBOTS)
def test_sim_tracker_converges_and_rejects_every_glitch(robot):
    """20 s of work, tracker at 20 Hz (1 mm noise, 5 % glitches of 3 cm), feedback 20 ms late:
    the estimate ends within 3 standard errors of the true lengths, and exactly the glitched
    samples were rejected."""
    ps = load_robot(robot)
    true_ps = _true_set(ps)
    sim = SimBackend(true_ps, None, realtime=False, seed=4, tcp_noise=0.001, latency_s=0.02,
                     faults={"tcp_glitch_rate": 0.05, "tcp_glitch_size": 0.03})
    sim.connect()
    try:
        tracker = SimTracker(sim, rate_hz=20.0)
        matcher = TcpMatcher(tolerance_s=0.015)
        est = OnlineEstimator(regressor_for(ps.family))
        updates = _operate(sim, tracker, matcher, est, 20.0, np.random.default_rng(4))
    finally:
        sim.close()
    assert tracker.stats.accepted == 400 and matcher.stats.matched >= 398 and matcher.stats.n_unmatched == 0
    assert sim.n_tcp_glitches >= 10
    rejected = sorted(t for u in updates for t in u.rejected_t)
    assert rejected == sorted(sim.tcp_glitch_times)
    u = updates[-1]
    assert u.p is not None and u.std is not None and u.identifiable
    z = (u.p - true_ps.p) / u.std
    assert np.all(np.abs(z) < 3.0), z
    assert np.all(np.abs(u.p - ps.p)[np.abs(true_ps.p - ps.p) > 0] > 0.01)       # it left the wrong twin


@pytest.mark.parametrize("robot", ROBOTS)
def test_sim_drift_is_followed_with_forgetting(robot):
    """l3 grows by 1 mm per 4 s on the true arm; with forget=0.98 and the tracker at 10 Hz the
    estimate follows with the lag forget/(1 - forget) * 0.1 s = 4.9 s (within 30 %)."""
    ps = load_robot(robot)
    sim = SimBackend(ps, None, realtime=False, seed=2, tcp_noise=0.001, drift="l3=+0.001/4")
    sim.connect()
    try:
        j = ps.family.param_names.index("l3")
        assert sim.true_lengths(20.0)["l3"] == pytest.approx(ps.lengths["l3"] + 0.005, abs=1e-15)
        tracker = SimTracker(sim, rate_hz=10.0)
        est = OnlineEstimator(regressor_for(ps.family), forget=0.98)
        updates = _operate(sim, tracker, TcpMatcher(), est, 60.0, np.random.default_rng(2))
    finally:
        sim.close()
    t = np.array([u.t for u in updates])
    got = np.array([np.nan if u.p is None else u.p[j] for u in updates])
    steady = t > 30.0
    rate = 0.001 / 4
    lag = float(np.mean(ps.lengths["l3"] + rate * t[steady] - got[steady]) / rate)
    assert abs(lag - 4.9) < 0.3 * 4.9, lag
    assert est.rls.n_rejected == 0
    # the TCP the tracker saw moved with the drift: the last estimate is ~14 mm past the start
    assert got[-1] - ps.lengths["l3"] > 0.012


def test_sim_tracker_polls_at_its_rate_on_the_tick_grid():
    ps = load_robot("hebi-rrr")
    sim = SimBackend(ps, None, realtime=False, seed=1, tcp_noise=0.0)
    sim.connect()
    try:
        tracker = SimTracker(sim, rate_hz=20.0)
        assert tracker.sigma is None                              # a noiseless tracker gives no sigma
        stamps = []
        for _ in range(100):
            sim.sleep(0.01)
            stamps += [s.t for s in tracker.poll()]
        assert len(stamps) == 20
        assert np.allclose(np.diff(stamps), 0.05, atol=1e-9)
        assert np.allclose(np.array(stamps) * 100, np.round(np.array(stamps) * 100), atol=1e-9)
        sim.faults.tcp_glitch_rate = 2.0
        with pytest.raises(BridgeFault, match="tcp_glitch_rate"):
            sim.measure_tcp()
    finally:
        sim.close()


@pytest.mark.parametrize("spec, rates", [
    ("l3=+0.001/60", {"l3": 0.001 / 60}),
    ("l3=-0.002/120, l2=0.00001", {"l3": -0.002 / 120, "l2": 0.00001}),
    ({"l4": 1e-5}, {"l4": 1e-5}),
    ("", {}),
])
def test_drift_specs(spec, rates):
    names = ("l1", "l2", "l3", "l4")
    got = parse_drift(spec, names)
    assert got.keys() == rates.keys() and all(got[k] == pytest.approx(v, rel=1e-12) for k, v in rates.items())


@pytest.mark.parametrize("spec", ["l9=0.001/60", "l3", "l3=fast", "l3=0.001/0", "l3=0.001/-5", "l3=1/1",
                                  "l3=nan", "l3=0.001/60,l3=0.001/60"])
def test_bad_drift_specs_are_one_clear_error(spec):
    with pytest.raises(ArmtwinError, match="expected NAME=METRES/SECONDS") as exc:
        parse_drift(spec, ("l1", "l2", "l3", "o1"))
    assert "\n" not in str(exc.value)
