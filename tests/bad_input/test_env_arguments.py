"""Class 3 (arguments of the Gymnasium environments): a bad keyword of ``gym.make`` or a bad reset
option is one ArmtwinError naming it and what was expected, before any table is filled; targets go
through the check ``train`` and ``pick-place`` make (clear of every obstacle, reachable freely).

``bins=1000`` once filled memory until the kernel killed the process (the size estimate was the
command line's only), ``bins="8"`` was a numpy TypeError, and a goal inside an obstacle was
accepted when the tolerance reached past the obstacle's surface. Both robots."""

from __future__ import annotations

import warnings

import gymnasium as gym
import pytest

import armtwin  # noqa: F401  (registers the environments)
from armtwin.errors import ArmtwinError
from armtwin.rl.envs import ReachEnv

#: a point inside an obstacle of each robot's default scene, and a tolerance that reaches out of it
INSIDE = {"hebi-rrr": ((0.27, 0.12, 0.15), "post", 0.08), "makeblock-rrp": ((0.12, 0.09, -0.08), "block", 0.06)}


def _make(env_id, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # gymnasium's checker on bad arguments
        return gym.make(env_id, **kw)


@pytest.mark.parametrize("robot", sorted(INSIDE))
@pytest.mark.parametrize("env_id", ["armtwin/Reach-v0", "armtwin/PickPlace-v0"])
@pytest.mark.parametrize("kw,needle", [
    ({"bins": 1000}, "1,000,000,000 grid states need about"),
    ({"bins": (400, 400, 400)}, "64,000,000 grid states"),
    ({"bins": "8"}, "bins is '8'; expected one whole number >= 2 or 3"),
    ({"bins": None}, "bins is None; expected one whole number >= 2 or 3"),
    ({"bins": 8, "cache_dir": 5}, "cache_dir is 5; expected a folder (a path), None for the default cache or False"),
])
def test_a_bad_keyword_is_named_before_any_fill(robot, env_id, kw, needle):
    with pytest.raises(ArmtwinError) as exc:
        _make(env_id, robot=robot, **kw)
    assert needle in str(exc.value) and "expected" in str(exc.value)


@pytest.mark.parametrize("robot", sorted(INSIDE))
def test_targets_inside_an_obstacle_are_refused(robot, tmp_path):
    point, obstacle, tol = INSIDE[robot]
    message = f"lies inside obstacle '{obstacle}'"
    with pytest.raises(ArmtwinError, match=f"goal .* {message}"):
        _make("armtwin/Reach-v0", robot=robot, bins=10, goal=point, tolerance=tol, cache_dir=tmp_path)
    env = _make("armtwin/Reach-v0", robot=robot, bins=10, tolerance=tol, cache_dir=tmp_path)
    env.reset(seed=0)
    base = env.unwrapped
    assert isinstance(base, ReachEnv)
    goal = base.goal.copy()
    with pytest.raises(ArmtwinError, match=f"goal .* {message}"):
        env.reset(options={"goal": point})
    assert (base.goal == goal).all()                     # nothing changed on the refused goal
    env.close()
    env = _make("armtwin/PickPlace-v0", robot=robot, bins=10, tolerance=tol, cache_dir=tmp_path)
    for option, what in (("pick", "pick point"), ("place", "place point")):
        with pytest.raises(ArmtwinError, match=f"{what} .* {message}"):
            env.reset(options={option: point})
    env.close()
