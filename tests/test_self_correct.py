"""The twin corrects itself while the arm works (armtwin.workflows.self_correct, bridge/correcting.py):
every sample checked by a loaded twin across swaps, the old twin kept until the new one is loaded,
numbered files never over another, a swap that waits where the new twin puts the arm in contact,
convergence within 3 standard errors and glitches rejected on the simulated arm (virtual clock)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from armtwin.bridge import SimBackend, SimTracker, mirror
from armtwin.bridge.stream import Estimate, Sample
from armtwin.errors import ArmtwinError
from armtwin.twin import Twin, load_scene
from armtwin.urdf import load_params, load_robot
from armtwin.workflows.self_correct import CorrectOptions, SelfCorrector, write_new

from _arms import arm4_urdf

ROBOTS = ["hebi-rrr", "makeblock-rrp"]
#: the family robots and the 4-joint URDF test arm (tests/_arms.py, tip "tool")
ARMS = [*ROBOTS, "arm4"]


def _wrong_and_true(robot, folder: Path | None = None) -> tuple[Any, Any]:
    """The demo's pair: the true arm is the built-in set, the twin is off by the family's deviation.
    ``"arm4"``: the twin is the 4-joint test arm (written under ``folder``), the true arm the same
    URDF with every origin translation of the chain off by up to 4 mm."""
    if robot == "arm4":
        from armtwin.identify import rewrite_chain_urdf

        assert folder is not None
        src = arm4_urdf(folder / "arm4", finger=True)
        twin = load_robot(src, tip="tool")
        model = twin.model()
        rng = np.random.default_rng(4)
        real = {k: model.parameter(k) + float(rng.uniform(-4.0, 4.0)) * 1e-3
                for k in model.parameter_names(offsets=False)}
        rewrite_chain_urdf(src, real, src.parent / "real.urdf")
        return load_robot(src.parent / "real.urdf", tip="tool"), twin
    true_ps = load_params(robot)
    assert true_ps.family.demo is not None
    dev = true_ps.family.demo.deviation
    twin_ps = true_ps.with_lengths({k: true_ps.lengths[k] + v for k, v in dev.items()}, name=f"{robot}-twin")
    return true_ps, twin_ps


def _truth(corrector: SelfCorrector, true: Any) -> np.ndarray:
    """The true arm's values of the estimated quantities: a family's lengths; a URDF chain's
    identifiable origin translations, each with the held ones it stands for folded in (a held
    column is a combination of identifiable ones: ``column(h) = sum c[k] column(k)``)."""
    if corrector.chain is None:
        return np.asarray(true.p, dtype=float)
    report = corrector.identifiability
    assert report is not None
    real, nominal = true.model(), corrector.chain.model
    p = {k: real.parameter(k) for k in corrector.names}
    for h in report.held:
        for k, c in report.relations[h].items():
            p[k] += c * (real.parameter(h) - nominal.parameter(h))
    return np.array([p[k] for k in corrector.names])


def _random_motion(sim, rng, hold_s=0.5):
    """The simulated arm goes to a random joint target every ``hold_s`` (it is only mirrored)."""
    ps = sim.true_ps
    state = {"next": 0.0}

    def on_cycle(js, sample):
        if js.t >= state["next"]:
            state["next"] = js.t + hold_s
            sim.write(rng.uniform(ps.lower, ps.upper))

    return on_cycle


@pytest.mark.parametrize("robot", ARMS)
@pytest.mark.parametrize("wait", [False, True])
def test_the_swap_never_leaves_a_sample_unchecked(robot, wait, tmp_path):
    """Mirror 15 s of a simulated arm whose twin is wrong: every published sample carries the
    collision verdict of exactly one loaded twin (counted per twin version: the counts equal the
    samples published while each version was in use), versions only grow, and without waiting
    the old twin checks the samples between the decision and the swap."""
    true_ps, twin_ps = _wrong_and_true(robot, tmp_path)
    scene = None if robot == "arm4" else load_scene("default", family=true_ps.family.name)
    sim = SimBackend(true_ps, scene, realtime=False, seed=3, tcp_noise=0.001)
    rng = np.random.default_rng(3)
    sim.connect()
    corrector = SelfCorrector(twin_ps, scene, SimTracker(sim, rate_hz=20.0),
                              options=CorrectOptions(out_dir=tmp_path, wait=wait))
    seen: list[int] = []
    estimates: list[Estimate] = []
    try:
        with Twin(twin_ps, scene) as twin:
            swap = corrector.attach(twin, close_retired=True)
            from armtwin.bridge.stream import SampleBus

            bus = SampleBus()
            bus.subscribe(lambda s: seen.append(swap.version) if isinstance(s, Sample) else None, inline=True)
            bus.subscribe(lambda e: estimates.append(e) if isinstance(e, Estimate) else None, inline=True)
            corrector.bus = bus
            move = _random_motion(sim, rng)

            def on_cycle(state, sample):
                move(state, sample)
                corrector.step(state, t_unix=sample.t)
                if corrector.building:    # the simulated loop runs faster than real time: leave the
                    time.sleep(0.005)     # background build the time a real 100 Hz loop leaves it

            stats = mirror(sim, swap, rate_hz=100.0, duration_s=15.0, bus=bus, on_cycle=on_cycle)
        counts = dict(swap.verdicts)
    finally:
        corrector.close()
        sim.close()
    assert stats.samples == len(seen) == sum(counts.values()) == 1501
    assert corrector.swaps, "a twin millimetres to centimetres wrong is swapped"
    assert seen == sorted(seen)
    assert {v: seen.count(v) for v in set(seen)} == {v: n for v, n in counts.items() if n}
    first = corrector.swaps[0]
    assert first["verdicts_before"] == seen.count(0)
    if not wait:       # the twin was built while the loop went on: the old one checked those samples
        assert first["t"] > first["decided_t"]
    else:              # waited for at the cycle of the decision (unless the arm stood where the new twin collides)
        assert first["t"] == pytest.approx(first["decided_t"] + 0.01 * first["deferred_cycles"], abs=1e-6), first
    assert estimates and estimates[-1].twin_version == corrector.version
    assert estimates[-1].names == corrector.names
    if robot != "arm4":
        assert corrector.names == tuple(true_ps.family.param_names)


@pytest.mark.parametrize("robot", ARMS)
def test_the_estimate_converges_and_every_glitch_is_rejected(robot, tmp_path):
    """30 s of mirrored random motion, the tracker at 20 Hz with 1 mm noise and 5 % of 5 cm
    glitches: the estimate ends within 3 standard errors of the true lengths, the gate rejected
    exactly the glitches, and the twin in use is within 1 mm of TCP of the truth everywhere."""
    from armtwin.workflows.self_correct import tcp_std

    true_ps, twin_ps = _wrong_and_true(robot, tmp_path)
    sim = SimBackend(true_ps, None, realtime=False, seed=5, tcp_noise=0.001,
                     faults={"tcp_glitch_rate": 0.05, "tcp_glitch_size": 0.05})
    sim.connect()
    corrector = SelfCorrector(twin_ps, None, SimTracker(sim, rate_hz=20.0),
                              options=CorrectOptions(out_dir=tmp_path, wait=True))
    try:
        with Twin(twin_ps, None) as twin:
            swap = corrector.attach(twin, close_retired=True)
            move = _random_motion(sim, np.random.default_rng(5))

            def on_cycle(state, sample):
                move(state, sample)
                corrector.step(state, t_unix=sample.t)

            mirror(sim, swap, rate_hz=100.0, duration_s=30.0, on_cycle=on_cycle)
    finally:
        corrector.close()
        sim.close()
    est = corrector.est
    assert est.p is not None and est.rls.std is not None
    truth = _truth(corrector, true_ps)
    z = (est.p - truth) / est.rls.std
    assert np.all(np.abs(z) < 3.0), z
    assert sim.n_tcp_glitches >= 15
    assert sorted(est.rls.rejected_t) == sorted(sim.tcp_glitch_times)
    rows, cov = corrector.config_rows, est.covariance
    assert rows is not None and cov is not None
    err = np.linalg.norm(rows @ (corrector.twin_p - truth), axis=-1).max()
    assert err < 0.001 + 3 * tcp_std(rows, cov), err
    summary = corrector.summary()
    assert summary["outliers"] == sim.n_tcp_glitches and summary["identifiable"]
    assert corrector.swaps
    if robot == "arm4":
        _check_corrected_urdf_arms(corrector, true_ps, twin_ps, tmp_path)
        return
    # the corrected sets are on disk, numbered, and load as parameter sets of the same robot family
    for s in corrector.swaps:
        ps = load_params(s["params"])
        assert ps.family.name == true_ps.family.name and ps.uncertainty is not None
        assert np.allclose(ps.p, [s["parameters"][k] for k in ps.family.param_names])


def _check_corrected_urdf_arms(corrector: SelfCorrector, true: Any, twin: Any, folder: Path) -> None:
    """Every corrected arm is a numbered robot TOML and URDF in ``folder`` (not beside the
    original), loads as a URDF robot of the same chain, limits and home with the estimate in its
    origins (the held ones as they were), and the last one's TCP is within a millimetre of the
    true arm's over the workspace while the twin's was off by millimetres."""
    from armtwin.urdf import UrdfRobot

    for k, s in enumerate(corrector.swaps, start=1):
        assert s["params"] == str(folder / f"arm4-corrected-{k}.toml")
        assert s["urdf"] == str(folder / f"arm4-corrected-{k}.urdf")
        robot = load_robot(s["params"])
        assert isinstance(robot, UrdfRobot) and robot.urdf_path.resolve() == Path(s["urdf"]).resolve()
        assert robot.joint_names == twin.joint_names and robot.model().tip == "tool"
        assert np.array_equal(robot.velocity, twin.velocity) and np.array_equal(robot.home, twin.home)
        model = robot.model()
        assert all(model.parameter(n) == v for n, v in s["parameters"].items())
        assert all(model.parameter(h) == twin.model().parameter(h) for h in corrector.summary()["held"])
    last = load_robot(corrector.swaps[-1]["params"])
    assert corrector.twin_ps.name == last.name == f"arm4-corrected-{len(corrector.swaps)}"
    Q = np.random.default_rng(9).uniform(twin.lower, twin.upper, size=(2000, twin.nq))
    worst = lambda r: float(np.linalg.norm(r.tcp(Q) - true.tcp(Q), axis=1).max())    # noqa: E731
    assert worst(twin) > 3e-3
    assert worst(last) < 1e-3, worst(last)


def test_numbered_files_never_replace_a_file(tmp_path):
    """A file of the next number already there (the user's) is skipped; write_new never replaces."""
    true_ps, twin_ps = _wrong_and_true("makeblock-rrp")
    mine = tmp_path / "makeblock-rrp-twin-corrected-1.toml"
    mine.write_text("# the user's own file\n")
    sim = SimBackend(true_ps, None, realtime=False, seed=1, tcp_noise=0.001, motion="sweep")
    sim.connect()
    corrector = SelfCorrector(twin_ps, None, SimTracker(sim), options=CorrectOptions(out_dir=tmp_path, wait=True))
    try:
        with Twin(twin_ps, None) as twin:
            swap = corrector.attach(twin, close_retired=True)
            mirror(sim, swap, rate_hz=100.0, duration_s=3.0, on_cycle=lambda st, s: corrector.step(st, t_unix=s.t))
    finally:
        corrector.close()
        sim.close()
    assert mine.read_text() == "# the user's own file\n"
    assert corrector.swaps and corrector.swaps[0]["params"] == str(tmp_path / "makeblock-rrp-twin-corrected-2.toml")
    assert not (tmp_path / "makeblock-rrp-twin-corrected-1.urdf").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]          # no temporary files left
    with pytest.raises(FileExistsError):
        write_new(mine, "other")
    assert mine.read_text() == "# the user's own file\n"


def test_a_swap_waits_where_the_new_twin_puts_the_arm_in_contact():
    """The offered twin puts the arm in collision where it stands (here: its scene has an
    obstacle there) while the twin in use does not: it is not swapped in until the arm stands
    where it is free; a held object moves over; verdicts are counted per version."""
    ps = load_robot("hebi-rrr")
    old = Twin(ps, "none")
    new = Twin(ps, "default")
    from armtwin.bridge.correcting import TwinSwap

    swap = TwinSwap(old)
    try:
        rng = np.random.default_rng(0)
        Q = rng.uniform(ps.lower, ps.upper, (400, 3))
        hit = next(q for q in Q if new.in_collision(q) and not old.in_collision(q))
        free = next(q for q in Q if not new.in_collision(q))
        swap.set_held(0.02)
        assert swap.in_collision(hit) is False and swap.verdicts == {0: 1}
        swap.offer(new, 1, "test")
        assert swap.commit(hit, t=1.0) is None and swap.pending == 1 and swap.deferred == 1
        assert "puts the arm in contact" in (swap.last_refusal or "")
        assert swap.current is old
        event = swap.commit(free, t=2.0)
        assert event is not None and event.version == 1 and event.deferred == 1 and event.verdicts_before == 1
        assert swap.current is new and new.held_radius == 0.02
        swap.in_collision(free)
        assert swap.verdicts == {0: 1, 1: 1}
        assert swap.retired == [(0, old)]
        swap.release()
        assert swap.retired == []
    finally:
        swap.close()


def test_bad_options_are_one_clear_error(tmp_path):
    for kwargs, match in [({"forget": 0.3}, "--forget"), ({"default_sigma": 2.0}, "--tcp-sigma"),
                          ({"out_dir": tmp_path / "missing"}, "an existing folder"), ({"gate_sigmas": 0.0}, "--gate")]:
        with pytest.raises(ArmtwinError, match=match):
            CorrectOptions(**kwargs).check()


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_twin_follows_a_drift_within_the_stated_lag(robot, tmp_path):
    """l3 grows by 1 mm per 4 s on the true arm; with forget=0.98 and the tracker at 10 Hz the
    estimate trails it by forget/(1 - forget) * 0.1 s = 4.9 s (within 30 %), and the twin in use
    follows: swapped again and again, never more than the lag's worth of drift plus 1.5 mm behind."""
    ps = load_params(robot)
    rate = 0.001 / 4
    sim = SimBackend(ps, None, realtime=False, seed=2, tcp_noise=0.001, drift="l3=+0.001/4")
    sim.connect()
    corrector = SelfCorrector(ps, None, SimTracker(sim, rate_hz=10.0),
                              options=CorrectOptions(out_dir=tmp_path, wait=True, forget=0.98))
    j = ps.family.param_names.index("l3")
    behind = []
    try:
        with Twin(ps, None) as twin:
            swap = corrector.attach(twin, close_retired=True)
            move = _random_motion(sim, np.random.default_rng(2))

            def on_cycle(state, sample):
                move(state, sample)
                corrector.step(state, t_unix=sample.t)
                if state.t > 30.0:
                    behind.append(sim.true_lengths(state.t)["l3"] - corrector.twin_p[j])

            mirror(sim, swap, rate_hz=100.0, duration_s=60.0, on_cycle=on_cycle)
    finally:
        corrector.close()
        sim.close()
    hist = [h for h in corrector.history if h["t"] > 30.0 and h["p"] is not None]
    lag = float(np.mean([(ps.lengths["l3"] + rate * h["t"] - h["p"][j]) / rate for h in hist]))
    assert abs(lag - 4.9) < 0.3 * 4.9, lag
    assert len(corrector.swaps) >= 5
    assert max(behind) < rate * 4.9 + 0.0015 and min(behind) > -0.0015, (min(behind), max(behind))
