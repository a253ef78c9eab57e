"""The Gymnasium environments on tables filled by a real twin: every observation x reward mode
on both robots, the exact model P, the shaping's policy invariance, reset options, seeding,
the registered step limit, frames, and a small learner (small grids, tables cached per run)."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import armtwin  # noqa: F401  (registers the environments)
from armtwin.rl.envs import FAMILY_DEFAULTS, PickPlaceEnv, ReachEnv
from armtwin.rl.planners import shortest_path
from armtwin.errors import ArmtwinError

ROBOTS = ("hebi-rrr", "makeblock-rrp")
IDS = ("armtwin/Reach-v0", "armtwin/PickPlace-v0")
SMALL: dict[str, dict[str, Any]] = {"hebi-rrr": {"bins": 10, "tolerance": 0.08}, "makeblock-rrp": {"bins": 10, "tolerance": 0.03}}


def make(env_id, robot="hebi-rrr", **kw) -> Any:
    return gym.make(env_id, robot=robot, **{**SMALL[robot], **kw})


def model_arrays(P):
    """next state, reward, terminated (n, 6) read from a toy_text ``P``."""
    n = len(P)
    ns, R, T = np.zeros((n, 6), np.int64), np.zeros((n, 6)), np.zeros((n, 6), bool)
    for s in range(n):
        for a in range(6):
            [(p, s2, r, t)] = P[s][a]
            assert p == 1.0
            ns[s, a], R[s, a], T[s, a] = s2, r, t
    return ns, R, T


def q_iteration(ns, R, T, gamma, tol=1e-13):
    Q = np.zeros(R.shape)
    while True:
        Q2 = R + gamma * np.where(T, 0.0, Q.max(axis=1)[ns])
        if np.abs(Q2 - Q).max() < tol:
            return Q2
        Q = Q2


def test_import_registers_light_entry_points_with_step_limits():
    code = ("import json, sys, armtwin, gymnasium as gym\n"
            "heavy = sorted(m for m in sys.modules if m.startswith(('pybullet', 'armtwin.rl', 'armtwin.twin')))\n"
            "specs = {i: [gym.spec(i).entry_point, gym.spec(i).max_episode_steps] for i in "
            "('armtwin/Reach-v0', 'armtwin/PickPlace-v0')}\n"
            "print(json.dumps([heavy, specs]))")
    heavy, specs = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                             check=True).stdout)
    assert heavy == []
    assert specs == {"armtwin/Reach-v0": ["armtwin.rl.envs:ReachEnv", 200],
                     "armtwin/PickPlace-v0": ["armtwin.rl.envs:PickPlaceEnv", 400]}


def _target(base, state):
    if isinstance(base, PickPlaceEnv):
        return base.place if state >= base.grid.n_states else base.pick
    return base.goal


@pytest.mark.parametrize("reward", ["sparse", "dense"])
@pytest.mark.parametrize("observation", ["index", "joints", "onehot"])
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_every_mode_passes_check_env_and_steps_as_P(robot, env_id, observation, reward):
    env = make(env_id, robot, observation=observation, reward=reward, render_mode="rgb_array")
    base = env.unwrapped
    check_env(base)
    P, g = base.P, base.grid
    n = 2 * g.n_states if env_id.endswith("PickPlace-v0") else g.n_states
    assert len(P) == base.n_states == n
    if observation == "index":
        assert base.observation_space == gym.spaces.Discrete(n)
    else:
        assert base.observation_space.dtype == np.float32
        assert base.observation_space.shape == ((n,) if observation == "onehot" else
                                                (13,) if n == 2 * g.n_states else (9,))
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=3)
    steps = 0
    for _ in range(300):
        s = info["state"]
        a = int(rng.integers(6))
        [(_, s2, r, t)] = P[s][a]
        obs, reward_got, term, trunc, info = env.step(a)
        steps += 1
        assert (info["state"], reward_got, term) == (s2, r, t)
        assert base.observation_space.contains(obs)
        expected = base.observe(s2)
        assert np.array_equal(obs, expected) if observation != "index" else obs == s2
        gs = s2 % g.n_states
        if observation == "joints":   # the documented layout
            np.testing.assert_allclose(obs[:3], 2 * (g.q(gs) - g.lower) / (g.upper - g.lower) - 1, atol=1e-6)
            np.testing.assert_allclose(obs[3:6], info["tcp"], atol=1e-6)
            np.testing.assert_allclose(obs[6:9], _target(base, s2), atol=1e-6)
            if n == 2 * g.n_states:
                assert obs[9] == info["phase"] == s2 // g.n_states
                np.testing.assert_allclose(obs[10:13], base.place, atol=1e-6)
        elif observation == "onehot":
            assert obs.sum() == 1.0 and obs[s2] == 1.0
        if term or trunc:
            obs, info = env.reset()
    assert steps == 300
    env.close()


@pytest.mark.parametrize("distance", ["route", "straight"])
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_dense_shaping_keeps_the_planners_policy_optimal(robot, env_id, distance):
    """Value iteration on the dense P: Q_dense = Q_sparse - Phi(s) for every state, so the
    planner's policy (shortest path on the sparse table) is greedy for the dense rewards and
    the greedy action is the planner's wherever it is unique."""
    sparse, dense = make(env_id, robot), make(env_id, robot, reward="dense", distance=distance)
    bs, bd = sparse.unwrapped, dense.unwrapped
    gamma = bd.gamma
    ns, Rs, Ts = model_arrays(bs.P)
    ns_d, Rd, Td = model_arrays(bd.P)
    assert np.array_equal(ns, ns_d) and np.array_equal(Ts, Td)
    assert not np.allclose(Rs, Rd)
    plan = shortest_path(*bs.transition_arrays(), gamma=gamma)
    Q_s, Q_d = q_iteration(ns, Rs, Ts, gamma), q_iteration(ns, Rd, Td, gamma)
    np.testing.assert_allclose(Q_s.max(axis=1), plan.value, atol=1e-9)
    np.testing.assert_allclose(Q_d - Q_s, np.broadcast_to(-bd.potential[:, None], Q_s.shape), atol=1e-8)
    rows = np.arange(len(ns))
    assert np.all(Q_d[rows, plan.policy] >= Q_d.max(axis=1) - 1e-8)
    top2 = np.sort(Q_s, axis=1)[:, -2:]
    unique = top2[:, 1] - top2[:, 0] > 1e-6
    assert unique.sum() > len(ns) // 10
    np.testing.assert_array_equal(np.argmax(Q_d, axis=1)[unique], plan.policy[unique])
    # the documented potential: Phi = success - shaping * d, d the metres to go
    k, success, failure = bd.shaping, bd.rewards[0], bd.rewards[1]
    d = (success - bd.potential) / k
    S = bd.grid.n_states
    tcp = np.vstack([bd.table.tcp] * (len(ns) // S)).astype(float)
    _, oc = bd.transition_arrays()
    if distance == "straight":
        straight = np.array([np.linalg.norm(tcp[s] - _target(bd, s)) for s in rows])
        if len(ns) == 2 * S:
            straight[:S] += np.linalg.norm(bd.pick - bd.place)
        np.testing.assert_allclose(d, straight, atol=1e-9)
    else:   # the shortest collision-free route: Bellman's equation over the TCP's moves
        step = np.linalg.norm(tcp[ns] - tcp[:, None], axis=2)
        moved = ns != rows[:, None]
        via = np.where(oc == 1, step, np.where((oc == 0) & moved, step + d[ns], np.inf)).min(axis=1)
        routed = via < d.max() - 1e-6
        assert routed.mean() > 0.5
        np.testing.assert_allclose(d[routed], via[routed], atol=1e-6)
        assert np.all(d >= np.array([np.linalg.norm(tcp[s] - _target(bd, s)) for s in rows]) - bd.tolerance - 1e-6)
    # the documented rewards: progress in metres less a step cost; success; collision
    neutral = (oc == 0) & (Rs == 0.0)
    expect = np.where(Ts & (oc == 1), k * d[:, None],
                      np.where(Ts, failure - success + k * d[:, None],
                               k * (d[:, None] - gamma * d[ns]) - (1 - gamma) * success))
    np.testing.assert_allclose(Rd[neutral | Ts], expect[neutral | Ts], atol=1e-9)
    # the default shaping keeps 0 <= Phi <= success: no collision scores above failure, no stay pays
    assert np.isclose(k, success / d.max())
    assert bd.potential.min() >= -1e-12 and bd.potential.max() <= success + 1e-12
    assert np.all(Rd[Ts & (oc == -1)] <= failure + 1e-12)
    assert np.all(Rd[(ns == rows[:, None]) & neutral] <= 1e-12)
    sparse.close()
    dense.close()


def test_reach_reset_options_are_honoured():
    env = make("armtwin/Reach-v0", observation="joints")
    base = env.unwrapped
    g = base.grid
    free = np.flatnonzero(~base.table.collides & ~base.goal_mask)
    q = g.q(free[5]) + 0.3 * g.step_size          # between grid states: the nearest is used
    obs, info = env.reset(seed=0, options={"start": q})
    assert info["state"] == free[5] and np.allclose(info["q"], g.q(free[5]))
    obs, info = env.reset(options={"start": int(free[9])})
    assert info["state"] == free[9]
    new_goal = (0.15, 0.3, 0.15)
    obs, info = env.reset(options={"goal": new_goal})
    np.testing.assert_allclose(obs[6:9], new_goal, atol=1e-6)
    assert np.allclose(base.goal, new_goal)
    wins = [(s, s2) for s in range(base.n_states) for a in range(6)
            for (_, s2, r, t) in base.P[s][a] if t and r == 1.0]
    assert wins and all(np.linalg.norm(base.table.tcp[s2] - new_goal) <= 0.08 + 1e-6 for _, s2 in wins)
    obs, info = env.reset(seed=4)                   # the goal stays until another is given
    np.testing.assert_allclose(obs[6:9], new_goal, atol=1e-6)
    assert not base.goal_mask[info["state"]]
    collides = int(np.flatnonzero(base.table.collides)[0])
    for options, match in (({"start": collides}, "collides"), ({"begin": 0}, "unknown reset option 'begin'"),
                           ({"start": base.n_states}, "outside"), ({"start": [0.0, 9.0, 0.0]}, "outside"),
                           ({"goal": (2.0, 0.0, 0.2)}, "out of reach"), ({"goal": (1, 2)}, "three finite")):
        with pytest.raises(ArmtwinError, match=match):
            env.reset(options=options)
    assert np.allclose(base.goal, new_goal)           # a rejected goal changes nothing
    env.close()
    direct = ReachEnv(**SMALL["hebi-rrr"], start=int(free[2]))
    assert direct.reset(seed=1)[1]["state"] == free[2] == direct.reset(seed=2)[1]["state"]
    direct.close()


def test_pick_place_reset_options_are_honoured():
    env = make("armtwin/PickPlace-v0", observation="joints")
    base = env.unwrapped
    S = base.grid.n_states
    held_free = np.flatnonzero(~base.table_held.collides & ~base.place_mask)
    obs, info = env.reset(seed=0, options={"start": int(S + held_free[3])})
    assert info["phase"] == 1 and info["state"] == S + held_free[3] and obs[9] == 1.0
    np.testing.assert_allclose(obs[6:9], base.place, atol=1e-6)
    pick, place = FAMILY_DEFAULTS["rrr"]["place"], FAMILY_DEFAULTS["rrr"]["pick"]   # swapped
    obs, info = env.reset(options={"pick": pick, "goal": place})
    assert info["phase"] == 0 and np.allclose(base.pick, pick) and np.allclose(base.place, place)
    np.testing.assert_allclose(obs[6:9], pick, atol=1e-6)
    np.testing.assert_allclose(obs[10:13], place, atol=1e-6)
    with pytest.raises(ArmtwinError, match="same point"):
        env.reset(options={"goal": place, "place": place})
    with pytest.raises(ArmtwinError, match="place point"):
        env.reset(options={"place": (0.0, 0.0, 2.0)})
    env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_solvable_starts_are_exactly_those_that_reach_the_target(robot, env_id):
    """``solvable=True`` (keyword, or reset option for one reset) draws only starts from which the
    planner reaches the target. With the tight motion proof no free start of hebi-rrr's default
    scene at 16 bins is walled in (a proof that refused clear moves walled in 6.5 % of them)."""
    kw = {"bins": 16} if (robot, env_id) == ("hebi-rrr", "armtwin/Reach-v0") else {}
    env = make(env_id, robot, **kw)
    base = env.unwrapped
    value = shortest_path(*base.transition_arrays()).value
    solvable = base.solvable_starts
    starts = np.flatnonzero(base.start_states)
    assert solvable.any() and not (solvable & ~base.start_states).any()
    assert np.array_equal(solvable[starts], value[starts] > 0)
    if kw:
        assert solvable[starts].all()                                  # none walled in
        drawn = [env.reset(seed=k)[1]["state"] for k in range(200)]
        assert base.start_states[drawn].all() and len(set(drawn)) > 150     # the default draws from all
    picked = [env.reset(seed=k, options={"solvable": True})[1]["state"] for k in range(200)]
    assert solvable[picked].all() and len(set(picked)) > 50
    fixed = make(env_id, robot, solvable=True, **kw)
    assert [fixed.reset(seed=k)[1]["state"] for k in range(200)] == picked
    unforced = [fixed.reset(seed=k, options={"solvable": False})[1]["state"] for k in range(200)]
    assert base.start_states[unforced].all()             # the option turned off for one reset: any start
    for bad in ("yes", 1):
        with pytest.raises(ArmtwinError, match="solvable must be True or False"):
            env.reset(options={"solvable": bad})
    with pytest.raises(ArmtwinError, match="solvable must be True or False"):
        make(env_id, robot, solvable="true", **kw)
    env.close()
    fixed.close()


def test_seeded_resets_are_reproducible_and_free():
    env = make("armtwin/Reach-v0")
    base = env.unwrapped
    starts = [env.reset(seed=k)[0] for k in range(20)]
    assert starts == [env.reset(seed=k)[0] for k in range(20)]
    assert len(set(starts)) > 10
    assert not base.table.collides[starts].any() and not base.goal_mask[starts].any()
    env.reset(seed=5)
    chain = [env.reset()[0] for _ in range(5)]
    env.reset(seed=5)
    assert chain == [env.reset()[0] for _ in range(5)]
    other = make("armtwin/Reach-v0", observation="joints", reward="dense")
    assert [other.reset(seed=k)[1]["state"] for k in range(20)] == starts   # same starts in every mode
    env.close()
    other.close()


def test_truncation_is_the_registrations_not_the_envs():
    env = make("armtwin/Reach-v0")
    base = env.unwrapped
    g = base.grid
    free = np.flatnonzero(~base.table.collides & ~base.goal_mask & (g.decode(np.arange(g.n_states))[:, 0] == 0))
    env.reset(options={"start": int(free[0])})
    for t in range(1, 201):      # action 0 at joint 1's lower end: a stay, neutral for ever
        _, r, term, trunc, _ = env.step(0)
        assert r == 0.0 and not term and trunc == (t == 200)
    short = make("armtwin/Reach-v0", max_episode_steps=7)
    short.reset(options={"start": int(free[0])})
    assert [short.step(0)[3] for _ in range(7)] == [False] * 6 + [True]
    direct = ReachEnv(**SMALL["hebi-rrr"], start=int(free[0]))
    direct.reset()
    assert not any(direct.step(0)[3] for _ in range(300))
    for e in (env, short, direct):
        e.close()


@pytest.mark.parametrize("robot", ROBOTS)
def test_family_defaults_are_reachable_and_bad_goals_rejected(robot):
    assert set(FAMILY_DEFAULTS) == {"rrr", "rrp"}
    for cls in (ReachEnv, PickPlaceEnv):
        env = cls(robot=robot)                      # the defaults: 16 bins, the family's targets
        value = shortest_path(*env.transition_arrays()).value
        starts = env._start_mask
        assert np.mean(value[starts] > 0) > 0.75
        env.close()
    far = (0.3, 0.0, 0.2) if robot == "makeblock-rrp" else (0.17, 0.05, -0.09)   # the other family's goal
    with pytest.raises(ArmtwinError, match=rf"goal \(.*\) m (is out of reach of {robot}|.*obstacle 'ground')"):
        ReachEnv(robot=robot, goal=far)
    with pytest.raises(ArmtwinError, match="pick point"):
        PickPlaceEnv(robot=robot, pick=far)
    bad: tuple[tuple[dict[str, Any], str], ...]
    bad = (({"observation": "pixels"}, "observation must be one of"), ({"reward": "shaped"}, "reward must be"),
           ({"gamma": 1.0}, "gamma"), ({"width": 8}, "width"), ({"tolerance": -1}, "tolerance"))
    for kw, match in bad:
        with pytest.raises(ArmtwinError, match=match):
            ReachEnv(robot=robot, bins=8, **kw)


def _colour_pixels(frame, rgb):
    """Pixels whose colour is nearest to ``rgb`` among the renderer's shades of it."""
    f = frame.astype(float) / 255.0
    c = np.asarray(rgb[:3], dtype=float)
    norm = np.linalg.norm(f, axis=2, keepdims=True) + 1e-9
    cos = (f / norm) @ (c / np.linalg.norm(c))
    return int(np.sum(cos > 0.985))


@pytest.mark.parametrize("robot", ROBOTS)
def test_frames_show_goal_and_trail_and_keep_the_arm_in_view(robot):
    from armtwin.rl.envs.base import _TRAIL_RGBA
    from armtwin.rl.envs.reach import _GOAL_RGBA
    from armtwin.twin._bullet import pb

    env = make("armtwin/Reach-v0", robot, render_mode="rgb_array", width=240, height=180)
    base = env.unwrapped
    s, info = env.reset(seed=2)
    frame = env.render()
    assert frame.shape == (180, 240, 3) and frame.dtype == np.uint8
    assert _colour_pixels(frame, _GOAL_RGBA) > 4
    trail0 = _colour_pixels(frame, _TRAIL_RGBA)
    plan = shortest_path(*base.transition_arrays())
    for _ in range(8):
        s, r, term, trunc, info = env.step(int(plan.policy[s]))
        if term:
            break
    assert _colour_pixels(env.render(), _TRAIL_RGBA) > trail0 + 4
    env.reset(seed=2)
    assert _colour_pixels(env.render(), _TRAIL_RGBA) <= trail0 + 1      # a new episode, a new trail
    # every reachable TCP and the base project inside the picture (PyBullet's own matrices)
    cam = base.camera
    view = np.array(pb.computeViewMatrixFromYawPitchRoll(cam["target"], cam["distance"], cam["yaw"], cam["pitch"],
                                                         0.0, 2)).reshape(4, 4).T
    proj = np.array(pb.computeProjectionMatrixFOV(45.0, 240 / 180, 0.01, 20.0)).reshape(4, 4).T
    pts = np.vstack([base.table.tcp, np.zeros((1, 3))])
    clip = (proj @ view @ np.c_[pts, np.ones(len(pts))].T).T
    ndc = clip[:, :2] / clip[:, 3:]
    assert np.all(np.abs(ndc) < 1.0) and np.max(np.abs(ndc)) > 0.7     # inside, and not tiny
    env.close()
    pp = make("armtwin/PickPlace-v0", robot, render_mode="rgb_array")
    pp.reset(seed=0)
    from armtwin.rl.envs.pickplace import _PICK_RGBA, _PLACE_RGBA

    frame = pp.render()
    assert frame.shape == (120, 160, 3)
    assert _colour_pixels(frame, _PICK_RGBA) > 2 and _colour_pixels(frame, _PLACE_RGBA) > 2
    pp.close()


def _tabular_on_joints(env, episodes, seed):
    """Q-learning keyed by the joint entries of the "joints" observation (rounded to the grid)."""
    g = env.unwrapped.grid
    gamma = env.unwrapped.gamma
    key = lambda o: tuple(np.rint((o[:3] + 1) / 2 * (g.bins - 1)).astype(int))  # noqa: E731
    Q: dict = {}
    rng = np.random.default_rng(seed)
    for ep in range(episodes):
        o, _ = env.reset(seed=seed * 100_000 + ep)
        k = key(o)
        while True:
            q = Q.setdefault(k, np.zeros(6))
            a = int(rng.integers(6)) if rng.random() < 0.1 else int(np.argmax(q + 1e-9 * rng.random(6)))
            o, r, term, trunc, _ = env.step(a)
            k2 = key(o)
            q[a] += 0.5 * (r + (0.0 if term else gamma * Q.setdefault(k2, np.zeros(6)).max()) - q[a])
            k = k2
            if term or trunc:
                break
    return lambda o: int(np.argmax(Q.get(key(o), np.zeros(6))))


def test_a_small_learner_reaches_the_goal_in_joints_mode():
    plan_env = make("armtwin/Reach-v0")
    plan = shortest_path(*plan_env.unwrapped.transition_arrays())
    seeds = range(5000, 5100)
    planner = np.mean([plan.value[plan_env.reset(seed=s)[0]] > 0 for s in seeds])
    plan_env.close()
    rates = {}
    for reward in ("sparse", "dense"):
        env = make("armtwin/Reach-v0", observation="joints", reward=reward, max_episode_steps=100)
        act = _tabular_on_joints(env, episodes=400, seed=0)
        wins = 0
        for s in seeds:
            o, info = env.reset(seed=s)
            while True:
                o, r, term, trunc, info = env.step(act(o))
                if term or trunc:
                    wins += info["is_success"]
                    break
        rates[reward] = wins / len(seeds)
        env.close()
    assert planner > 0.8
    assert rates["dense"] >= 0.6 * planner              # learns the task from the dense reward
    assert rates["dense"] >= rates["sparse"] + 0.2      # and faster than from the sparse one


def test_vector_envs_with_gymnasium_make_vec():
    envs = gym.make_vec("armtwin/Reach-v0", num_envs=2, vectorization_mode="sync", observation="joints",
                        reward="dense", **SMALL["hebi-rrr"])
    obs, info = envs.reset(seed=0)
    assert obs.shape == (2, 9) and obs.dtype == np.float32
    single = make("armtwin/Reach-v0")
    assert list(info["state"]) == [single.reset(seed=k)[0] for k in (0, 1)]      # env k seeded with seed + k
    single.close()
    obs, reward, term, trunc, info = envs.step(np.array([1, 4]))
    assert obs.shape == (2, 9) and reward.shape == (2,)
    envs.close()
