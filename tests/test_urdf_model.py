"""The kinematic robot model: FK against sympy (families) and pinocchio (URDFs), the analytic
Jacobian against finite differences, chain selection, named quantities and structural errors.
Pure numpy: no PyBullet here (tests/test_twin_model_body.py compares with PyBullet)."""

from __future__ import annotations

from pathlib import Path

import importlib
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.errors import ArmtwinError
from armtwin.urdf import RobotModel, load_robot, load_urdf

from _arms import ARM4, EXTERNAL, arm4_urdf, external_urdf, random_q

#: pinocchio (pip package ``pin``, the test extra): an independent URDF parser and FK; no stubs
pin: Any = importlib.import_module("pinocchio")

BUILTINS = ["hebi-rrr", "makeblock-rrp"]
URDF_ARMS = ["arm4", "kuka", "xarm", "panda"]


@pytest.fixture(scope="module")
def arm4_path(tmp_path_factory) -> Path:
    return arm4_urdf(tmp_path_factory.mktemp("arm4"))


def _model(name: str, arm4_path: Path) -> RobotModel:
    if name in BUILTINS:
        return load_robot(name).model()
    if name == "arm4":
        return load_urdf(arm4_path)
    return load_urdf(external_urdf(name), tip=EXTERNAL[name][1])


@pytest.mark.parametrize("name", BUILTINS)
def test_family_model_equals_the_symbolic_model(name):
    ps = load_robot(name)
    model = ps.model()
    assert model.nq == ps.family.n_joints and model.joint_names == ps.family.joint_names
    assert model.joint_types == ps.family.joint_types and (model.base, model.tip) == ("base_link", "tcp")
    assert np.array_equal(model.lower, ps.lower) and np.array_equal(model.velocity, ps.velocity)
    Q = random_q(model, 500, 1)
    assert np.abs(model.tcp(Q) - ps.tcp(Q)).max() < 1e-12
    assert np.abs(model.fk(Q)[:, :3, 3] - ps.tcp(Q)).max() < 1e-12
    # the tcp link's frame in frames() is the tip; every rotation is orthonormal
    F = model.frames(Q)
    assert np.allclose(F[:, model.link_names.index("tcp")], model.fk(Q), atol=1e-15)
    assert np.allclose(F[..., :3, :3] @ np.swapaxes(F[..., :3, :3], -1, -2), np.eye(3), atol=1e-12)
    # a changed length moves the model exactly as it moves the symbolic one
    moved = ps.with_lengths({"l2": ps.lengths["l2"] + 0.01})
    assert np.abs(moved.model().tcp(Q) - moved.tcp(Q)).max() < 1e-12
    assert np.abs(moved.model().tcp(Q) - model.tcp(Q)).max() > 1e-3


def _pin_frames(path: Path, model: RobotModel, Q: np.ndarray) -> np.ndarray:
    """base2link of every model link by pinocchio (its own URDF parser and kinematics)."""
    pm = pin.buildModelFromUrdf(str(path))
    data = pm.createData()
    out = np.empty((len(Q), len(model.link_names), 4, 4))
    for i, q in enumerate(Q):
        qp = pin.neutral(pm)
        for name, value in model.configuration(q).items():
            jm = pm.joints[pm.getJointId(name)]
            if jm.nq == 2:                                  # pinocchio's continuous joint: (cos, sin)
                qp[jm.idx_q:jm.idx_q + 2] = [np.cos(value), np.sin(value)]
            else:
                qp[jm.idx_q] = value
        pin.framesForwardKinematics(pm, data, qp)
        base_inv = np.linalg.inv(data.oMf[pm.getFrameId(model.base)].homogeneous)
        for k, link in enumerate(model.link_names):
            out[i, k] = base_inv @ data.oMf[pm.getFrameId(link)].homogeneous
    return out


@pytest.mark.parametrize("name", [*BUILTINS, *URDF_ARMS])
def test_fk_of_every_link_equals_pinocchio(name, arm4_path, tmp_path):
    model = _model(name, arm4_path)
    if name in BUILTINS:
        path = tmp_path / f"{name}.urdf"
        path.write_text(load_robot(name).urdf())
    else:
        path = arm4_path if name == "arm4" else external_urdf(name)
    Q = random_q(model, 25, 2)
    F = model.frames(Q)
    assert np.abs(F - _pin_frames(path, model, Q)).max() < 1e-9
    assert np.abs(model.fk(Q) - F[:, model.link_names.index(model.tip)]).max() < 1e-12


def test_a_sub_chain_equals_pinocchio_relative_to_its_base():
    path = external_urdf("panda")
    model = load_urdf(path, base="panda_link2", tip="panda_link5")
    assert model.joint_names == ("panda_joint3", "panda_joint4", "panda_joint5")
    assert set(model.held) == {"panda_joint1", "panda_joint2", "panda_joint6", "panda_joint7",
                               "panda_finger_joint1", "panda_finger_joint2"}
    Q = random_q(model, 10, 3)
    assert np.abs(model.frames(Q) - _pin_frames(path, model, Q)).max() < 1e-9


@pytest.mark.parametrize("name", ["hebi-rrr", "panda"])
def test_a_model_pickles_for_worker_processes(name, arm4_path):
    import pickle

    model = _model(name, arm4_path)
    copy = pickle.loads(pickle.dumps(model))
    Q = random_q(model, 10, 9)
    assert copy.joint_names == model.joint_names and copy.held == model.held
    assert np.array_equal(copy.frames(Q), model.frames(Q))


@pytest.mark.parametrize("name", [*BUILTINS, *URDF_ARMS])
def test_jacobian_equals_finite_differences(name, arm4_path):
    model = _model(name, arm4_path)
    Q = random_q(model, 8, 4)
    J = model.jacobian(Q)
    assert J.shape == (8, 3, model.nq)
    h = 1e-6
    for k in range(model.nq):
        dq = np.zeros(model.nq)
        dq[k] = h
        fd = (model.tcp(Q + dq) - model.tcp(Q - dq)) / (2 * h)
        assert np.abs(J[:, :, k] - fd).max() < 1e-8, model.joint_names[k]


XARM = load_urdf(external_urdf("xarm"))


@settings(max_examples=20, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6))
def test_fk_is_vectorised_over_any_leading_shape(values):
    model = XARM
    q = np.clip(np.array(values), model.lower, model.upper)
    one = model.fk(q)
    batch = model.fk(np.broadcast_to(q, (2, 3, 6)))
    assert one.shape == (4, 4) and batch.shape == (2, 3, 4, 4)
    assert np.array_equal(batch[1, 2], one) and np.allclose(model.tcp(q), one[:3, 3], atol=1e-15)
    assert model.frames(q).shape == (len(model.link_names), 4, 4)


def test_default_tip_with_several_leaves_is_one_error_listing_them():
    with pytest.raises(ArmtwinError, match="several leaf links.*panda_leftfinger, panda_rightfinger, "
                                           "panda_grasptarget; expected one: choose the tip link"):
        load_urdf(external_urdf("panda"))


def test_fingers_off_the_chain_are_held_and_said_so(tmp_path):
    # one finger: the only leaf, so the default chain ends in it (five joints); the tool cuts it off
    whole = load_urdf(arm4_urdf(tmp_path, finger=True))
    assert (whole.tip, whole.nq, whole.held) == ("finger", 5, {})
    model = load_urdf(arm4_urdf(tmp_path, finger=True), tip="tool")
    assert model.nq == 4 and model.held == {"finger_joint": 0.005}         # 0 clipped into [0.005, 0.03]
    assert model.notes == ["joint 'finger_joint' (prismatic) is off the chain base -> tool: held at 0.005 m"]
    assert model.mounts == {"finger": "tool"}
    Q = random_q(model, 5, 5)
    finger = model.link_frame(Q, "finger")
    expected = model.fk(Q) @ np.array([[1, 0, 0, 0], [0, 1, 0, 0.005], [0, 0, 1, 0.01], [0, 0, 0, 1.0]])
    assert np.abs(finger - expected).max() < 1e-12
    assert model.configuration(Q[0]) == {**dict(zip(model.joint_names, Q[0].tolist())), "finger_joint": 0.005}


def test_xarm_default_chain_runs_from_the_root_through_the_world_joint():
    model = load_urdf(external_urdf("xarm"))
    assert (model.root, model.base, model.tip, model.nq) == ("world", "world", "link6", 6)
    assert [j.name for j in model.chain][:2] == ["world_joint", "joint1"] and model.held == {}


@pytest.mark.parametrize("base, tip, message", [
    ("panda_link5", "panda_link2", "the tip 'panda_link2' is not below the base 'panda_link5'"),
    (None, "no_such_link", "no link named 'no_such_link' for the tip"),
    ("panda_link8", "panda_hand", "no movable joint between 'panda_link8' and 'panda_hand'"),
])
def test_chain_selection_errors(base, tip, message):
    with pytest.raises(ArmtwinError, match=message):
        load_urdf(external_urdf("panda"), base=base, tip=tip)


def _variant(old: str, new: str) -> str:
    assert old in ARM4
    return ARM4.replace(old, new, 1)


BAD = {
    "duplicate link": (_variant('<link name="link2b"/>', '<link name="link2b"/><link name="link1"/>'),
                       "two links are named 'link1'"),
    "duplicate joint": (_variant('<joint name="joint4"', '<joint name="joint3"'), "two joints are named 'joint3'"),
    "missing parent": (_variant('<parent link="link3"/>', '<parent link="link9"/>'),
                       "joint 'joint4' names parent link 'link9', which does not exist"),
    "two roots": (_variant('<link name="link2b"/>', '<link name="link2b"/><link name="loose"/>'),
                  "exactly one root link.*got 2: base, loose"),
    "two parents": (_variant('<child link="tool"/>', '<child link="link3"/>'),
                    "link 'link3' is the child of two joints \\('joint3' and 'tool_joint'\\)"),
    "lower above upper": (_variant('lower="-1.6" upper="1.6"', 'lower="1.6" upper="-1.6"'),
                          "joint 'joint2' limits must have lower < upper"),
    "infinite limit": (_variant('lower="-2.8"', 'lower="-inf"'), "joint 'joint1' \\(revolute\\) needs finite <limit"),
    "no limit": (_variant('<limit lower="0" upper="0.1" effort="20" velocity="0.2"/>', ""),
                 "joint 'joint3' \\(prismatic\\) needs finite <limit"),
    "zero axis": (_variant('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'), "joint 'joint2' axis must be a finite non-zero"),
    "nan origin": (_variant('xyz="0.1 0 0.02"', 'xyz="0.1 nan 0.02"'), "joint 'joint4' origin must be finite"),
    "zero velocity": (_variant('velocity="0.2"', 'velocity="0"'), "joint 'joint3' velocity limit must be > 0"),
    "floating": (_variant('"joint3" type="prismatic"', '"joint3" type="floating"'), "joint 'joint3' is floating"),
    "mimic on the chain": (_variant('<axis xyz="1 0 1"/>', '<axis xyz="1 0 1"/><mimic joint="joint1"/>'),
                           "joint 'joint4' on the chain mimics 'joint1'"),
    "missing mesh": (_variant("meshes/link2.obj\"/></geometry></collision>", "meshes/gone.obj\"/></geometry></collision>"),
                     "link 'link2' collision 1: mesh 'package://arm4_description/meshes/gone.obj' not found"),
    "mesh format": (_variant("../meshes/base.stl", "../meshes/base.ply"), "link 'base' collision 1: mesh"),
    "negative size": (_variant('<box size="0.06 0.03 0.03"/>', '<box size="0.06 -0.03 0.03"/>'),
                      "link 'link4' collision 1 box dimensions must be 3 positive"),
    "not xml": ("<robot name='x'><link name=", "cannot parse the URDF"),
    "entities": ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaa">]>' + ARM4.split("?>", 1)[1],
                 "declares XML entities"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_structural_problems_are_one_error_naming_the_element(case, tmp_path):
    text, message = BAD[case]
    if case == "mesh format":
        arm4_urdf(tmp_path)
        (tmp_path / "arm4_description" / "meshes" / "base.ply").write_text("ply\n")
    path = arm4_urdf(tmp_path, text=text)
    with pytest.raises(ArmtwinError, match=message) as info:
        load_urdf(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_named_quantities_read_and_replace(arm4_path):
    model = load_urdf(arm4_path)
    names = model.parameter_names()
    assert names[:3] == ("joint1.origin.x", "joint1.origin.y", "joint1.origin.z")
    assert "elbow_fixed.origin.x" in names and "tool_joint.origin.y" in names and names[-1] == "joint4.offset"
    assert len(names) == 3 * len(model.chain) + model.nq
    assert model.parameter("joint2.origin.z") == 0.15 and model.parameter("joint3.offset") == 0.0
    moved = model.with_parameters({"tool_joint.origin.x": 0.08, "joint4.offset": 0.2})
    assert moved.parameter("tool_joint.origin.x") == 0.08 and model.parameter("tool_joint.origin.x") == 0.06
    q = random_q(model, 1, 6)[0]
    # an offset is the same as commanding the joint further by it
    shifted = q + np.array([0, 0, 0, 0.2])
    assert np.allclose(moved.fk(q), model.with_parameters({"tool_joint.origin.x": 0.08}).fk(shifted), atol=1e-14)
    for bad in ("joint9.origin.x", "joint1.origin.w", "elbow_fixed.offset", "joint1"):
        with pytest.raises(ArmtwinError, match=f"unknown model quantity '{bad}'"):
            model.parameter(bad)


def test_check_q_names_the_joint_and_accepts_any_turn_of_a_continuous_joint(arm4_path):
    model = load_urdf(arm4_path)
    assert model.units == ("rad", "rad", "m", "rad") and model.continuous.tolist() == [False, False, False, True]
    assert np.array_equal(model.check_q([0.1, 0.2, 0.05, 12.0]), [0.1, 0.2, 0.05, 12.0])
    with pytest.raises(ArmtwinError, match=r"joint3 = 0.2 m is outside arm4's limits \[0, 0.1\] m"):
        model.check_q([0.1, 0.2, 0.2, 0.0])
    with pytest.raises(ArmtwinError, match=r"must be 4 numbers \(joint1, joint2, joint3, joint4\)"):
        model.check_q([0.1, 0.2, 0.05])
    assert np.asarray(model.within_limits(np.array([[0, 0, 0.05, 9.0], [3.0, 0, 0, 0]]))).tolist() == [True, False]
