"""The Gymnasium environments of a URDF arm with four joints: Discrete(2n) actions, joint
observations with n joints, P equal to step, no default goal without a family."""

from __future__ import annotations

import numpy as np
import pytest

from gymnasium.spaces import Discrete

from armtwin.errors import ArmtwinError
from armtwin.rl import Grid, PickPlaceEnv, ReachEnv
from armtwin.urdf import load_robot

from _arms import arm4_urdf


@pytest.fixture(scope="module")
def arm4(tmp_path_factory):
    return load_robot(arm4_urdf(tmp_path_factory.mktemp("arm4"), finger=True), tip="tool")


def _goal(robot, bins, q):
    grid = Grid.for_robot(robot, bins)
    return robot.tcp(grid.q(grid.nearest(q)))


def test_reach_env_of_a_four_joint_arm(arm4):
    from gymnasium.utils.env_checker import check_env

    goal = _goal(arm4, 3, [0.0, 0.0, 0.05, 0.0])
    env = ReachEnv(robot=arm4, scene="none", bins=3, goal=goal, observation="joints", cache_dir=False)
    try:
        assert isinstance(env.action_space, Discrete) and env.action_space.n == 8
        assert env.observation_space.shape == (4 + 6,)
        assert env.grid.n_joints == 4 and env.n_states == 81
        obs, info = env.reset(seed=3)
        assert np.shape(obs) == (10,) and info["q"].shape == (4,)
        s = env.state
        assert s is not None
        for a in range(8):
            env.reset(options={"start": s})
            _, r, term, _, _ = env.step(a)
            assert env.P[s][a] == [(1.0, env.state, r, term)]
        check_env(env, skip_render_check=True)
        with pytest.raises(ArmtwinError, match="4 numbers"):
            env.reset(options={"start": [0.0, 0.0, 0.0]})
    finally:
        env.close()


def test_a_urdf_robot_needs_its_targets(arm4):
    with pytest.raises(ArmtwinError, match="no default goal for a URDF robot"):
        ReachEnv(robot=arm4, scene="none", bins=3, cache_dir=False)
    with pytest.raises(ArmtwinError, match="no default pick for a URDF robot"):
        PickPlaceEnv(robot=arm4, scene="none", bins=3, cache_dir=False)
