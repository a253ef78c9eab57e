"""How long the safety layer waits for a motion to settle: from where the arm really stands, at the
speed the device really moves each joint (a Makeblock lead-screw axis is slow), and a settle fault
that prints its errors with units.

It used to budget twice the path's duration from the path's *first point* at the ramp speed, plus
5 s: a pick-and-place planned from home, started where a previous ``execute`` left the linear axis
38 mm away, ran out of time 3.8 mm short ("settle: did not reach ... within 9.38 s").
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from armtwin.bridge import BridgeFault, FirmwareEmulator, MakeblockBackend, SafeArm, SimBackend
from armtwin.urdf import load_robot
from armtwin.workflows.travel import settle_tolerance

MB = load_robot("makeblock-rrp")
#: the issue's path: from home to the place point's joints (the linear axis 7.5 mm down)
PATH = np.array([[0.0, 0.0, 0.0], [-0.2262, 0.997, -0.0075]])


class _SlowSim(SimBackend):
    """The simulated arm, declaring a device speed per joint (``joint_speed``)."""

    device_speed: "np.ndarray | None" = None

    @property
    def joint_speed(self):
        return self.device_speed


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_the_budget_counts_from_the_arm_at_the_slower_of_ramp_and_device(robot, make_twin):
    ps = load_robot(robot)
    twin = make_twin(ps, None)
    backend = _SlowSim(ps, None, realtime=False)
    arm = SafeArm(backend, twin)
    ramp = ps.velocity                          # the ramp: max_step per cycle = velocity * period
    start, path = ps.home, np.array([ps.home, np.clip(ps.home + 0.4 * (ps.upper - ps.home), ps.lower, ps.upper)])
    expected = float(np.max(np.abs(path[1] - path[0]) / ramp))
    assert arm.motion_seconds(start, path) == pytest.approx(expected)
    elsewhere = ps.lower + 0.1 * (ps.upper - ps.lower)       # the arm stands away from the path's start
    assert arm.motion_seconds(elsewhere, path) == pytest.approx(
        float(np.max(np.abs(path[0] - elsewhere) / ramp)) + expected)
    backend.device_speed = 0.5 * ramp                          # a device slower than the ramp on every joint
    assert arm.motion_seconds(start, path) == pytest.approx(2 * expected)
    assert arm.motion_budget(start, path) == pytest.approx(4 * expected + 5.0)


def test_the_makeblock_speed_is_its_servos_rpm_through_the_lead_screw():
    ramp = MakeblockBackend(MB, "/dev/null")
    assert ramp.joint_speed[2] == pytest.approx(MB.velocity[2])    # the fastest joint sets the MOVE rpm
    assert np.all(ramp.joint_speed[:2] >= MB.velocity[:2])
    slow = MakeblockBackend(MB, "/dev/null", speed_rpm=5.0)
    assert slow.joint_speed == pytest.approx(5.0 * 2 * np.pi / 60 * np.abs(MB.mapping_scale))
    assert slow.joint_speed[2] < MB.velocity[2] / 5            # 0.67 mm/s: the budget must wait for it


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_a_settle_fault_prints_rounded_errors_with_units(robot, make_twin):
    ps = load_robot(robot)
    backend = SimBackend(ps, None, realtime=False)
    backend.connect()
    try:
        arm = SafeArm(backend, make_twin(ps, None))
        target = np.clip(ps.home + 0.5 * (ps.upper - ps.home), ps.lower, ps.upper)
        with pytest.raises(BridgeFault) as exc:
            arm.move_to(target, settle_tol=0.001, timeout_s=0.05)
    finally:
        backend.close()
    msg = str(exc.value)
    assert exc.value.kind == "settle"
    numbers = re.findall(r"-?\d+\.\d+ (rad|mm)", msg)
    assert numbers.count("mm") == 3 * ("prismatic" in ps.family.joint_types)
    assert len(numbers) == 9 and "within 0.1 s" in msg, msg
    assert not re.search(r"\d\.\d{5,}", msg), msg            # no 0.010471975511965976


def _emulator_at(q_model) -> FirmwareEmulator:
    """The firmware emulator with its servos standing at model joints ``q_model``."""
    emu = FirmwareEmulator(watchdog_ms=500)
    deg = np.degrees((np.asarray(q_model, dtype=float) - MB.mapping_offset) / MB.mapping_scale)
    emu.angles, emu.targets = [float(d) for d in deg], [float(d) for d in deg]
    return emu.start()


@pytest.mark.slow
@pytest.mark.parametrize("start", [(0.5, 0.8, -0.046), (-1.2, -1.6, -0.065), (1.5, 2.0, -0.04)],
                         ids=["after-execute", "axis-at-bottom", "all-joints-far"])
def test_a_long_linear_axis_move_settles_on_the_emulator_from_where_the_arm_stands(start, make_twin):
    """The emulated board (whole-degree servos at the commanded rpm, the lead screw's 45 rpm) starts
    where a previous run left it; a path planned from home still settles within its budget (each
    case moves the linear axis 32-58 mm: 6-11 s of the emulator's real time)."""
    emu = _emulator_at(start)
    try:
        backend = MakeblockBackend(MB, emu.port)
        with backend:
            arm = SafeArm(backend, make_twin(MB, None))
            budget = arm.motion_budget(np.asarray(start), PATH)
            state = arm.follow(PATH, settle_tol=settle_tolerance(MB, 0.0005))
        assert budget > 2 * (abs(start[2]) + abs(PATH[1, 2])) / MB.velocity[2]
    finally:
        emu.stop()
    tol = arm.settle_floor(settle_tolerance(MB, 0.0005))
    assert np.all(np.abs(state.q - PATH[-1]) <= tol)
