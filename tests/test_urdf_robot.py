"""The robot type: a family parameter set or a URDF robot behind one interface; load_robot of a
built-in name, a parameter-set TOML, a URDF path or a robot TOML naming a URDF; --base/--tip;
overrides; what needs a family says so (pure Python, no PyBullet)."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.urdf import ParameterSet, UrdfRobot, load_robot, parse_robot_toml, require_family

from _arms import arm4_urdf, external_urdf, random_q

SHARED = ("name", "nq", "joint_names", "joint_types", "units", "lower", "upper", "velocity", "effort", "tracking",
          "mapping_scale", "mapping_offset", "home", "default_scene", "task_tolerance", "task_held_radius", "kind")


@pytest.fixture(scope="module")
def arm4(tmp_path_factory):
    return arm4_urdf(tmp_path_factory.mktemp("arm4"), finger=True)


def _robots(arm4):
    return [load_robot("hebi-rrr"), load_robot("makeblock-rrp"), load_robot(arm4, tip="tool"),
            load_robot(external_urdf("kuka"))]


def test_both_kinds_answer_the_shared_interface(arm4):
    for robot in _robots(arm4):
        for attr in SHARED:
            getattr(robot, attr)
        model = robot.model()
        assert robot.nq == model.nq == len(robot.joint_names) == len(robot.lower) == len(robot.velocity)
        assert robot.joint_names == model.joint_names and robot.joint_types == model.joint_types
        Q = random_q(model, 20, 3)
        assert np.allclose(robot.tcp(Q), model.tcp(Q), atol=1e-12)
        assert np.all(robot.within_limits(Q))
        assert robot.check_q(robot.home).shape == (robot.nq,)
        assert robot.urdf().lstrip().startswith("<") and len(robot.urdf_hash()) == 64
        again = parse_robot_toml(robot.to_toml(), "<again>")
        assert type(again) is type(robot) and again.joint_names == robot.joint_names
        assert np.array_equal(again.velocity, robot.velocity) and np.array_equal(again.home, robot.home)
        assert again.urdf() == robot.urdf()


def test_a_urdf_robot_from_its_path_and_chain(arm4):
    r = load_robot(arm4, tip="tool")
    assert isinstance(r, UrdfRobot) and r.kind == "urdf"
    assert r.nq == 4 and r.joint_names == ("joint1", "joint2", "joint3", "joint4")
    assert r.model().tip == "tool" and r.default_scene == "none"
    assert any("finger_joint" in line for line in r.notes)          # held off the chain, and it says so
    sub = load_robot(arm4, tip="link3")
    assert sub.joint_names == ("joint1", "joint2", "joint3")
    mid = load_robot(external_urdf("kuka"), base="lbr_iiwa_link_2", tip="lbr_iiwa_link_5")
    assert mid.joint_names == ("lbr_iiwa_joint_3", "lbr_iiwa_joint_4", "lbr_iiwa_joint_5")
    assert str(external_urdf("kuka").name) in mid.to_toml()


def test_the_mesh_paths_of_the_twins_text_are_absolute(arm4):
    text = load_robot(arm4, tip="tool").urdf()
    assert "package://" not in text and "../meshes" not in text
    assert str(arm4.parent.parent / "meshes" / "base.stl") in text


def test_a_robot_toml_names_a_urdf_relative_to_itself(arm4, tmp_path):
    toml = arm4.parent / "my-arm.toml"
    toml.write_text('name = "my-arm"\nurdf = "arm4.urdf"\ntip = "tool"\nhome = [0.1, 0.2, 0.03, 0.0]\n'
                    "[limits]\nvelocity = [1, 1, 0.05, 2]\ntracking = [0.1, 0.1, 0.01, 0.1]\n"
                    "[mapping]\nscale = [1, -1, 1, 1]\noffset = [0, 0.5, 0, 0]\n")
    r = load_robot(toml)
    assert isinstance(r, UrdfRobot) and r.name == "my-arm"
    assert np.allclose(r.home, [0.1, 0.2, 0.03, 0.0]) and np.allclose(r.velocity, [1, 1, 0.05, 2])
    assert r.tracking is not None and np.allclose(r.mapping_scale, [1, -1, 1, 1])
    other = load_robot(toml, tip="link3")                        # another chain: per-joint values back to defaults
    assert other.nq == 3 and np.allclose(other.home, 0.0)


def test_overrides_of_a_urdf_robot(arm4):
    r = load_robot(arm4, ["limits.velocity=1,2,0.1,3", "name=x", "home=0,0,0.05,0"], tip="tool")
    assert r.name == "x" and np.allclose(r.velocity, [1, 2, 0.1, 3]) and np.isclose(r.home[2], 0.05)
    with pytest.raises(ArmtwinError, match="unknown parameter for a URDF robot"):
        load_robot(arm4, ["l3=0.2"], tip="tool")
    with pytest.raises(ArmtwinError, match="list of 4 numbers"):
        load_robot(arm4, ["limits.velocity=1,2"], tip="tool")
    with pytest.raises(ArmtwinError, match="outside"):
        load_robot(arm4, ["home=0,0,0.5,0"], tip="tool")


def test_wrong_chains_and_kinds_are_one_error(arm4):
    with pytest.raises(ArmtwinError, match="--base/--tip choose the chain of a URDF"):
        load_robot("hebi-rrr", tip="tcp")
    with pytest.raises(ArmtwinError, match="no link|not a link|link"):
        load_robot(arm4, tip="nonexistent")
    with pytest.raises(ArmtwinError, match="needs a robot family's parameter set"):
        require_family(load_robot(arm4, tip="tool"), "the per-point method")
    assert isinstance(require_family(load_robot("hebi-rrr"), "x"), ParameterSet)


def test_a_missing_velocity_limit_is_filled_in_and_said(tmp_path, arm4):
    text = arm4.read_text().replace('effort="5" velocity="1.5"/>', 'effort="5"/>', 1)
    path = arm4.parent / "novel.urdf"
    path.write_text(text)
    r = load_robot(path, tip="tool")
    assert r.velocity[0] == 1.0 and any("no velocity limit" in n and "joint1" in n for n in r.notes)


def test_family_sets_name_their_joints_in_messages():
    ps = load_robot("hebi-rrr")
    with pytest.raises(ArmtwinError, match=r"3 numbers \(joint1, joint2, joint3"):
        ps.check_q([0.0, 0.0])
    assert ps.model() is ps.model()          # built once per set
