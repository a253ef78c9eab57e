"""The simulated arm and the safety layer: one test per fault kind (virtual clock)."""
import time

import numpy as np
import pytest

from armtwin.bridge import BridgeFault, SafeArm, SimBackend, SimFaults, execute_path, mirror
from armtwin.urdf import load_robot

PS = load_robot("hebi-rrr")


@pytest.fixture
def sim():
    b = SimBackend(PS, None, realtime=False, seed=7)
    b.connect()
    yield b
    b.close()


@pytest.fixture
def twin(make_twin):
    return make_twin(PS, None)


def _arm(sim, twin, **kw):
    return SafeArm(sim, twin, **kw)


def test_move_to_settles_faster_than_real_time(sim, twin):
    arm = _arm(sim, twin)
    t0 = time.perf_counter()
    s = arm.move_to([1.0, 0.6, -0.8], settle_tol=0.005, timeout_s=10)
    wall = time.perf_counter() - t0
    assert np.allclose(s.q, [1.0, 0.6, -0.8], atol=0.005)
    assert sim.clock() >= 1.0 / PS.velocity[0] * 0.9       # the arm needed ~0.67 s of its time
    assert wall < 0.5 * sim.clock()
    steps = np.diff(np.array([q for _, q in sim.written]), axis=0)
    assert np.all(np.abs(steps) <= arm.max_step + 1e-12)


def test_no_device_at_start(twin):
    b = SimBackend(PS, faults=SimFaults(no_device=True), realtime=False)
    with pytest.raises(BridgeFault) as exc:
        b.connect()
    assert exc.value.kind == "no-device"


def test_feedback_timeout(sim, twin):
    arm = _arm(sim, twin, max_missed=3)
    arm.read()
    sim.faults.drop_feedback = True
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([0.5, 0.5, 0.5])
    assert exc.value.kind == "timeout" and sim.n_stops >= 1


def test_stale_feedback(twin):
    b = SimBackend(PS, latency_s=0.3, realtime=False)
    b.connect()
    b.sleep(0.5)
    arm = _arm(b, twin, stale_after_s=0.1)
    with pytest.raises(BridgeFault) as exc:
        arm.read()
    assert exc.value.kind == "stale" and "300 ms old" in str(exc.value)


def test_latency_within_threshold_is_fine(twin):
    b = SimBackend(PS, latency_s=0.03, realtime=False)
    b.connect()
    s = _arm(b, twin, stale_after_s=0.1).move_to([0.3, 0.3, 0.3], settle_tol=0.01)
    assert np.allclose(s.q, 0.3, atol=0.01)


def test_frozen_sequence(sim, twin):
    arm = _arm(sim, twin, max_missed=4)
    arm.read()
    sim.sleep(0.01)
    arm.read()
    sim.faults.freeze_seq = True
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([0.5, 0.5, 0.5])
    assert exc.value.kind == "frozen" and sim.n_stops >= 1


def test_disconnect_mid_run(sim, twin):
    arm = _arm(sim, twin)
    sim.faults.disconnect_after = 30
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([1.5, 0.5, 0.5])
    assert exc.value.kind == "disconnected" and "disconnected" in arm.stats.faults


def test_out_of_limit_command_is_clamped(sim, twin):
    arm = _arm(sim, twin)
    s = arm.move_to([5.0, 9.0, 0.3], settle_tol=0.01, timeout_s=10)
    assert np.allclose(s.q, [PS.upper[0], PS.upper[1], 0.3], atol=0.01)
    assert arm.stats.clamped >= 1
    sent = np.array([q for _, q in sim.written])
    assert np.all(sent <= PS.upper + 1e-12) and np.all(sent >= PS.lower - 1e-12)


@pytest.mark.parametrize("bad", [[0.1, float("nan"), 0.0], [0.1, 0.2], [0.1, 0.2, 0.3, 0.4]])
def test_nan_and_wrong_length_commands_rejected(sim, twin, bad):
    arm = _arm(sim, twin)
    with pytest.raises(BridgeFault) as exc:
        arm.move_to(bad)
    assert exc.value.kind == "command"
    assert len(sim.written) == 0                              # nothing reached the arm


def test_step_spike_is_limited(sim, twin):
    arm = _arm(sim, twin, max_step=0.01)
    path = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [1.5, 1.2, -1.0], [1.5, 1.2, -1.0]])  # a spike
    s = arm.follow(path, settle_tol=0.01)
    sent = np.array([q for _, q in sim.written])
    assert np.max(np.abs(np.diff(sent, axis=0))) <= 0.01 + 1e-12
    assert arm.stats.step_limited > 50 and np.allclose(s.q, path[-1], atol=0.01)


def test_tracking_error_aborts(sim, twin):
    arm = _arm(sim, twin, tracking_tol=0.05)
    sim.faults.stall_joint = 1                                # joint 2 stops moving
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([0.0, 1.0, 0.0])
    assert exc.value.kind == "tracking" and "joint 2" in str(exc.value)
    assert sim.n_stops >= 1


def test_offset_feedback_is_a_tracking_error(sim, twin):
    arm = _arm(sim, twin, tracking_tol=0.05)
    arm.read()
    sim.faults.feedback_offset = np.array([0.0, 0.0, 0.2])
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([0.2, 0.2, 0.2])
    assert exc.value.kind == "tracking" and "joint 3" in str(exc.value)


def test_predicted_collision_aborts(make_twin):
    from armtwin.twin import load_scene

    scene = load_scene("default", family="rrr")
    twin = make_twin(PS, scene)
    b = SimBackend(PS, scene, realtime=False)
    b.connect()
    arm = SafeArm(b, twin)
    with pytest.raises(BridgeFault) as exc:
        arm.move_to([0.45, 0.39, -0.39])                      # into the default scene's post
    assert exc.value.kind == "collision"
    assert not any(twin.in_collision(q) for _, q in b.written)  # the colliding command was not sent
    b.close()


def test_ctrl_c_stops_the_arm_first(sim, twin):
    calls = []

    def on_state(state, q_cmd):
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt

    arm = _arm(sim, twin, on_state=on_state)
    with pytest.raises(KeyboardInterrupt):
        arm.move_to([1.0, 1.0, 1.0])
    assert sim.n_stops == 1


def test_execute_path_report(twin):
    true_ps = PS.with_lengths({"l3": 0.27})
    b = SimBackend(true_ps, realtime=False, tcp_noise=0.0, seed=1)
    b.connect()
    path = np.linspace([0.0, 0.0, 0.0], [0.8, 0.5, 0.4], 20)
    rep = execute_path(SafeArm(b, twin), path, settle_tol=0.005, measure_tcp=b.measure_tcp)
    assert np.allclose(rep.final_q, path[-1], atol=0.005)
    assert rep.tcp_error < 0.005                               # twin TCP of the measured joints
    assert rep.measured_tcp_error is not None                  # measure_tcp was given
    assert 0.005 < rep.measured_tcp_error < 0.02               # the true arm's l3 is 1 cm longer
    assert rep.cycles > 10 and np.all(rep.max_tracking_error < 0.1)
    b.close()


def test_mirror_counts_and_logs(sim, twin, tmp_path):
    sim.write([0.5, 0.5, 0.5])
    got = []
    stats = mirror(sim, twin, rate_hz=100, duration_s=1.0, log_path=tmp_path / "m.csv", on_sample=got.append)
    assert stats.samples == 101 and stats.dropped == 0 and len(got) == 101
    rows = (tmp_path / "m.csv").read_text().splitlines()
    assert len(rows) == 102 and rows[0].startswith(",".join(twin.params.family.joint_names) + ",x,y,z,t")
    last = rows[-1].split(",")
    assert np.allclose([float(v) for v in last[:3]], 0.5, atol=1e-9)
    assert np.allclose([float(v) for v in last[3:6]], twin.tcp([0.5, 0.5, 0.5]), atol=1e-6)
    assert got[-1].seq == 101


def test_reading_twice_within_a_cycle_is_not_frozen(sim, twin):
    arm = _arm(sim, twin, max_missed=2)
    seqs = {arm.read().seq for _ in range(20)}              # no time passes: one sample
    assert len(seqs) == 1
    sim.faults.freeze_seq = True
    sim.sleep(0.02)
    arm.read()
    sim.sleep(0.02)
    with pytest.raises(BridgeFault) as exc:
        arm.read()                                          # 40 ms > 2.5 cycles without a new sample
    assert exc.value.kind == "frozen"
