"""The twin of a URDF nobody here wrote: link names from the model, the TCP at the model's tip,
the base frame as the world, held joints at their holds, meshes by absolute path, pairs touching
at every pose excluded and reported, and verdicts equal to a naive PyBullet loop state by state."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from armtwin.twin import parse_scene
from armtwin.urdf import load_robot

from _arms import arm4_urdf, external_urdf, random_q
from _naive import NaiveChecker, naive_for

SCENE = parse_scene('name = "blocks"\n[ground]\nz = 0.0\n'
                    '[[obstacle]]\nname = "post"\nshape = "box"\nsize = [0.06, 0.06, 0.5]\nposition = [-0.25, 0.15, 0.25]\n'
                    '[[obstacle]]\nname = "ball"\nshape = "sphere"\nradius = 0.08\nposition = [0.1, -0.35, 0.4]\n')


@pytest.fixture(scope="module")
def arm4(tmp_path_factory):
    return arm4_urdf(tmp_path_factory.mktemp("arm4"), finger=True)


def _robot(name, arm4):
    if name == "arm4":
        return load_robot(arm4, tip="tool")
    if name == "kuka-mid":                       # a chain that starts above the root
        return load_robot(external_urdf("kuka"), base="lbr_iiwa_link_2", tip="lbr_iiwa_link_6")
    return load_robot(external_urdf(name), tip=dict(panda="panda_hand").get(name))


@pytest.mark.parametrize("name", ["arm4", "kuka", "xarm", "kuka-mid"])
def test_twin_tcp_and_frames_follow_the_model(name, arm4, make_twin):
    robot = _robot(name, arm4)
    twin = make_twin(robot)
    Q = random_q(robot.model(), 40, 7)
    _, tcp = twin.check_batch(Q)
    assert np.abs(tcp - robot.tcp(Q)).max() < 5e-7          # float32 in PyBullet
    assert twin.tcp_index == twin.link_index[robot.model().tip]
    assert twin.movable == [twin.joint_index[n] for n in robot.joint_names]


def test_held_joints_stay_at_their_holds(arm4, make_twin):
    robot = load_robot(arm4, tip="tool")                 # finger_joint held at 0.005 m
    twin = make_twin(robot)
    twin.set_q(robot.home)
    finger = twin.joint_index["finger_joint"]
    assert p.getJointState(twin.robot_id, finger, physicsClientId=twin.client)[0] == pytest.approx(0.005)


def test_pairs_touching_at_every_pose_are_found_and_excluded(make_twin):
    robot = load_robot(external_urdf("panda"), tip="panda_hand")
    twin = make_twin(robot)
    assert ("panda_leftfinger", "panda_rightfinger") in twin.touching_pairs
    assert all(pair in twin.allowed_pairs for pair in twin.touching_pairs)
    # each of them is in contact at every sampled pose: alone, it would make every state collide
    Q = random_q(robot.model(), 30, 11)
    for a, b in twin.touching_pairs:
        naive = NaiveChecker(twin.urdf_text, robot.joint_names, held=robot.model().held)
        naive.self_pairs, naive.obstacle_pairs = [(a, b)], []
        assert naive.verdicts(Q).all(), (a, b)
        naive.close()
    # a pair that merely collides somewhere is still checked
    assert not set(twin.touching_pairs) & {("panda_link2", "panda_link6"), ("panda_hand", "panda_link2")}


def test_families_keep_their_pairs(make_twin):
    twin = make_twin(load_robot("hebi-rrr"), "default")
    assert twin.touching_pairs == () and ("base_link", "ground") in twin.allowed_pairs


@pytest.mark.parametrize("name", ["arm4", "kuka", "kuka-mid"])
def test_verdicts_equal_a_naive_pybullet_loop(name, arm4, make_twin):
    robot = _robot(name, arm4)
    twin = make_twin(robot, SCENE)
    naive = naive_for(twin)
    try:
        Q = random_q(robot.model(), 150, 5)
        ours = twin.check_batch(Q)[0]
        assert np.array_equal(ours, naive.verdicts(Q))
        assert np.array_equal(twin.collides_unchecked(Q[::-1]), ours[::-1])     # order never matters
        assert 0 < ours.sum() < len(Q)
    finally:
        naive.close()


def test_check_and_render_of_any_arm(arm4, make_twin):
    from armtwin.twin.selftest import self_test

    robot = load_robot(arm4, tip="tool")
    twin = make_twin(robot, SCENE)
    results = {r.name: r for r in self_test(twin, samples=200)}
    assert all(r.ok for r in results.values()), results
    assert "collision shapes load" in results and "mesh" in results["collision shapes load"].detail
    img = twin.render(robot.home, width=64, height=48)
    assert img.shape == (48, 64, 3) and img.std() > 5          # the fitted camera sees the arm
