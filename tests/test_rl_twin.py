"""Tables filled by a real twin, the Gymnasium environments, policy files and the CLI."""

import numpy as np
import pytest

from armtwin.rl import Grid, goal_states, outcomes, plan, rollout, shortest_path
from armtwin.rl.policy_io import load_policy, save_policy
from armtwin.rl.table import build_table
from armtwin.errors import ArmtwinError
from armtwin.urdf import load_robot

GOAL = (0.3, 0.0, 0.2)


@pytest.fixture(scope="module")
def ps():
    return load_robot("hebi-rrr")


def test_table_matches_the_twin_state_by_state(make_twin, ps, tmp_path):
    twin = make_twin(ps, "default")
    grid = Grid.for_robot(ps, (9, 8, 10))
    table = build_table(twin, grid, cache_dir=tmp_path, workers=1)
    Q = grid.q(np.arange(grid.n_states))
    col, tcp = twin.check_batch(Q)
    assert np.array_equal(table.collides, col)
    assert 0 < col.sum() < grid.n_states
    np.testing.assert_allclose(table.tcp, tcp, atol=1e-5)
    assert table.meta["plane_symmetry"] is True
    # motions: symmetric; a motion flagged free is free all along (dense interpolation), and a
    # motion between free states flagged colliding touches, or passes within the proof's
    # minimum travel of touching, somewhere (41 samples: up to D / 40 between them)
    from armtwin.rl.motion import MIN_GAP_M

    ns = table.next_state
    for a in range(6):
        moved = ns[:, a] != np.arange(grid.n_states)
        back = table.motion_collides[ns[moved, a], a ^ 1]
        assert np.array_equal(table.motion_collides[moved, a], back)
    rng = np.random.default_rng(3)
    free_checked = 0
    for s in rng.integers(0, grid.n_states, 600):
        a = int(rng.integers(0, 6))
        s2 = ns[s, a]
        if s2 == s or col[s] or col[s2] or table.motion_collides[s, a]:
            continue
        dense = Q[s] + np.linspace(0, 1, 41)[:, None] * (Q[s2] - Q[s])
        assert not twin.check_batch(dense)[0].any()
        free_checked += 1
    D = float(np.max(table.meta["motion_margins"]) * 2 * (max(table.meta["motion_samples"]) + 1))
    assert table.motion_up is not None
    refused = [(s, j) for j in range(3) for s in np.flatnonzero(table.motion_up[:, j])]
    for s, j in refused[:40]:
        s2 = ns[s, 2 * j + 1]
        assert not col[s] and not col[s2]
        dense = Q[s] + np.linspace(0, 1, 41)[:, None] * (Q[s2] - Q[s])
        assert min(twin.clearance(q) for q in dense) < MIN_GAP_M + D / 40
    assert free_checked > 50 and len(refused) >= 1
    # the cache returns the same arrays
    again = build_table(twin, grid, cache_dir=tmp_path)
    assert again.key == table.key
    assert np.array_equal(again.motion_collides, table.motion_collides)


def test_thin_wall_is_not_tunnelled(make_twin, ps, tmp_path):
    """A 1 cm wall between two coarse grid states: the endpoints are free, the motion is not."""
    from armtwin.twin import parse_scene

    scene = parse_scene('name = "wall"\n[[obstacle]]\nname = "wall"\nshape = "box"\n'
                        'size = [0.3, 0.01, 0.3]\nposition = [0.3, 0.0, 0.1]\n')
    twin = make_twin(ps, scene)
    grid = Grid(np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.2, 0.2]), (3, 2, 2))
    table = build_table(twin, grid, cache_dir=False, workers=1)
    s_left, s_right = grid.encode([0, 0, 0]), grid.encode([2, 0, 0])
    assert not table.collides[s_left] and not table.collides[s_right]
    mid = grid.encode([1, 0, 0])
    assert table.collides[mid] or table.motion_collides[s_left, 1] or table.motion_collides[mid, 1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pruned_fill_equals_the_twin_on_random_scenes(make_twin, ps, seed):
    """The rotational prune only skips states that are provably free: on random boxes and
    spheres around the arm the fill's verdicts equal a state-by-state twin check."""
    from armtwin.twin import parse_scene

    rng = np.random.default_rng(seed)
    lines = ['name = "random"', "[ground]", "z = 0.0"]
    for k in range(4):
        r, phi, z = rng.uniform(0.1, 0.45), rng.uniform(-np.pi, np.pi), rng.uniform(0.02, 0.4)
        pos = [float(r * np.cos(phi)), float(r * np.sin(phi)), float(z)]
        if k % 2:
            lines += ["[[obstacle]]", f'name = "o{k}"', 'shape = "sphere"', f"radius = {rng.uniform(0.02, 0.06)}",
                      f"position = {pos}"]
        else:
            lines += ["[[obstacle]]", f'name = "o{k}"', 'shape = "box"', f"size = {rng.uniform(0.02, 0.12, 3).tolist()}",
                      f"position = {pos}", f"rpy = [0.0, 0.0, {rng.uniform(-1, 1)}]"]
    twin = make_twin(ps, parse_scene("\n".join(lines)))
    grid = Grid.for_robot(ps, (23, 11, 13))
    table = build_table(twin, grid, cache_dir=False, workers=1, motions=False)
    assert table.meta["plane_symmetry"] is True
    assert table.meta["twin_checks"] < grid.n_states          # the prune did skip states
    col, _ = twin.check_batch(grid.q(np.arange(grid.n_states)))
    assert 0 < col.sum() < grid.n_states
    np.testing.assert_array_equal(table.collides, col)


def test_planners_agree_on_twin_table_and_rollout_reaches_goal(make_twin, ps, tmp_path):
    twin = make_twin(ps, "default")
    table = build_table(twin, Grid.for_robot(ps, 12), cache_dir=tmp_path)
    mask = goal_states(table, GOAL, 0.06)
    out = outcomes(table, mask)
    res = [plan(n, table.next_state, out) for n in ("value", "policy", "shortest")]
    for r in res[:2]:
        np.testing.assert_allclose(r.value, res[2].value, atol=1e-9)
    start = int(np.flatnonzero((res[2].value > 0) & ~mask & ~table.collides)[0])
    path = rollout(res[0].policy, table.next_state, out, start, 500)
    assert mask[path[-1]] and not table.collides[path].any()
    with pytest.raises(ArmtwinError, match="nearest reachable TCP"):
        goal_states(table, (2.0, 0, 0), 0.01)


def test_policy_file_roundtrip_and_errors(make_twin, ps, tmp_path):
    from armtwin.twin import load_scene

    scene = load_scene("default", family="rrr")
    twin = make_twin(ps, scene)
    table = build_table(twin, Grid.for_robot(ps, 8), cache_dir=tmp_path)
    out = outcomes(table, goal_states(table, GOAL, 0.08))
    res = shortest_path(table.next_state, out)
    path = tmp_path / "p.npz"
    save_policy(path, ps=ps, scene=scene, table=table, goal=GOAL, tolerance=0.08, outcome=out, result=res,
                gamma=0.95, rewards=(1, -1, 0))
    pf = load_policy(path, ps)
    assert np.array_equal(pf.policy, res.policy) and pf.grid == table.grid
    assert pf.scene().hash() == scene.hash()
    with pytest.raises(ArmtwinError, match="trained for robot"):
        load_policy(path, ps.with_lengths({"l2": 0.2}))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(path.read_bytes()[:300])
    with pytest.raises(ArmtwinError, match="not a readable policy file"):
        load_policy(bad)


def test_reach_env_check_env_and_q_learning(ps):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from armtwin.rl import ReachEnv

    env = gym.make("armtwin/Reach-v0", bins=8, goal=GOAL, tolerance=0.08,
                   max_episode_steps=60, cache_dir=False, render_mode="rgb_array")
    check_env(env.unwrapped)
    base = env.unwrapped
    assert isinstance(base, ReachEnv) and isinstance(base.observation_space, gym.spaces.Discrete)
    sp = shortest_path(base.table.next_state, base.outcome)
    free = np.flatnonzero(~base.table.collides & (sp.value >= 0.95 ** 4) & (sp.value < 0.95 ** 2))
    base.start = int(free[0])      # a start a few moves from the goal
    s0, _ = env.reset(seed=0)
    assert base.P[s0][1][0][1] == base.table.next_state[s0, 1]
    # tabular Q-learning, written here (FrozenLake style)
    rng = np.random.default_rng(0)
    Q = np.zeros((base.observation_space.n, 6))
    for episode in range(1500):
        s, _ = env.reset(seed=episode)
        for _ in range(60):
            a = int(rng.integers(6)) if rng.random() < 0.5 else int(np.argmax(Q[s]))
            s2, r, term, trunc, _ = env.step(a)
            Q[s, a] += 0.5 * (float(r) + 0.95 * (0 if term else Q[s2].max()) - Q[s, a])
            s = s2
            if term or trunc:
                break
    s, _ = env.reset(seed=999)
    term, r, info = False, 0.0, {}
    for _ in range(60):
        s, r, term, trunc, info = env.step(int(np.argmax(Q[s])))
        if term or trunc:
            break
    assert term and r == 1.0
    assert np.linalg.norm(info["tcp"] - np.array(GOAL)) <= 0.08 + 1e-6
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    env.close()


def test_pick_place_env_phases(ps):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from armtwin.rl import PickPlaceEnv

    env = gym.make("armtwin/PickPlace-v0", bins=10, pick=(0.3, -0.1, 0.1), place=(0.15, 0.3, 0.15),
                   tolerance=0.1, cache_dir=False)
    base = env.unwrapped
    assert isinstance(base, PickPlaceEnv) and isinstance(base.observation_space, gym.spaces.Discrete)
    check_env(base)
    S = base.grid.n_states
    assert base.observation_space.n == 2 * S
    ns, oc = base.transition_arrays()
    res = shortest_path(ns, oc)
    start = np.flatnonzero(res.value[:S] > 0)[0]
    base.start = int(start)
    s, _ = env.reset(seed=1)
    phases = []
    term, r = False, 0.0
    for _ in range(400):
        s, r, term, trunc, info = env.step(int(res.policy[s]))
        phases.append(info["phase"])
        if term or trunc:
            break
    assert res.value[env.reset(seed=1)[0]] > 0
    assert term and r == 1.0 and phases[-1] == 1 and phases[0] == 0


def test_cli_train_run_pick_place(tmp_path, monkeypatch, capsys):
    from armtwin.cli import main

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    pol = tmp_path / "p.npz"
    assert main(["train", "hebi-rrr", "--goal", *map(str, GOAL), "--bins", "10", "--tolerance", "0.06",
                 "-o", str(pol)]) == 0
    assert main(["run", str(pol), "--start", "0", "0.4", "0", "--render", str(tmp_path / "r.gif")]) == 0
    assert "reached the goal" in capsys.readouterr().out
    assert (tmp_path / "r.gif").stat().st_size > 0
    assert main(["pick-place", "hebi-rrr", "--pick", "0.3", "-0.1", "0.1", "--place", "0.15", "0.3", "0.15",
                 "--bins", "12", "--tolerance", "0.06"]) == 0
    out = capsys.readouterr().out
    assert "pick" in out and "place" in out and "home" in out
    for argv in (["train", "hebi-rrr", "--goal", "3", "0", "0", "--bins", "6", "-o", str(tmp_path / "x.npz")],
                 ["train", "nobot", "--goal", "0", "0", "0", "-o", str(tmp_path / "x.npz")],
                 ["run", str(tmp_path / "missing.npz")],
                 ["run", str(pol), "--start", "0", "-0.5", "0"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("armtwin: error:") and err.count("\n") == 1


def _random_scene(rng):
    from armtwin.twin import parse_scene

    lines = ['name = "random"', "[ground]", "z = 0.0"]
    for k in range(4):
        r, phi, z = rng.uniform(0.12, 0.45), rng.uniform(-np.pi, np.pi), rng.uniform(0.02, 0.4)
        pos = [float(r * np.cos(phi)), float(r * np.sin(phi)), float(z)]
        rpy = rng.uniform(-1, 1, 3).tolist()
        kind = ("box", "sphere", "cylinder", "box")[k]
        lines += ["[[obstacle]]", f'name = "o{k}"', f'shape = "{kind}"', f"position = {pos}", f"rpy = {rpy}"]
        if kind == "box":
            lines.append(f"size = {rng.uniform(0.02, 0.12, 3).tolist()}")
        elif kind == "sphere":
            lines.append(f"radius = {rng.uniform(0.02, 0.06)}")
        else:
            lines += [f"radius = {rng.uniform(0.01, 0.05)}", f"length = {rng.uniform(0.02, 0.2)}"]
    return parse_scene("\n".join(lines))


def _sampled_motion_proof(twin, grid, collides, margins, samples):
    """The motion proof by brute force: the twin's clearance at every sample of every move between
    free neighbours, ends included — joint 1 against the obstacles (a rotation keeps self and
    ground distances), joints 2 and 3 against everything."""
    from armtwin.rl.motion import interior_fractions, motion_samples
    from armtwin.twin.clearance import Clearance

    S = grid.n_states
    Q = grid.q(np.arange(S))
    idx = grid.decode(np.arange(S))
    strides = grid.strides()
    up = np.zeros((S, 3), dtype=bool)
    for j in range(3):
        s = np.flatnonzero(idx[:, j] < grid.bins[j] - 1)
        s = s[~collides[s] & ~collides[s + strides[j]]]
        t = np.concatenate([[0.0], interior_fractions(samples[j]), [1.0]])
        X = motion_samples(Q[s], j, grid.step_size[j], t, twin.params.upper[j])
        clear = Clearance(twin, self_pairs=j > 0, ground=j > 0)
        ok = (clear(X, margins[j]) >= margins[j]).reshape(len(s), len(t)).all(axis=1)
        up[s[~ok], j] = True
    return up


@pytest.mark.parametrize("seed,bins,held", [(0, (9, 7, 8), None), (1, (15, 11, 13), None), (2, (11, 9, 9), 0.03),
                                            (3, (25, 13, 15), None)])
def test_motion_proof_is_sound_and_tighter_than_uniform_sampling(make_twin, ps, seed, bins, held):
    """The fill decides most samples from numpy bounds. It refuses no move that asking the twin's
    clearance at uniform samples (the former proof: half their spacing everywhere) proves, and
    proves many it could not; every move it marks free stays clear of everything when sampled
    densely, and every move it refuses touches, or passes within the proof's minimum travel of
    touching, somewhere (coarse grids have interior samples)."""
    from armtwin.rl.motion import MIN_GAP_M
    from armtwin.twin.clearance import Clearance

    rng = np.random.default_rng(seed)
    twin = make_twin(ps, _random_scene(rng))
    twin.set_held(held)
    grid = Grid.for_robot(ps, bins)
    table = build_table(twin, grid, cache_dir=False, workers=1)
    col, _ = twin.check_batch(grid.q(np.arange(grid.n_states)))
    assert np.array_equal(table.collides, col)
    uniform = _sampled_motion_proof(twin, grid, col, table.meta["motion_margins"], table.meta["motion_samples"])
    up = table.motion_up
    assert up is not None and not (up & ~uniform).any()
    assert 0 < uniform.sum() and up.sum() < uniform.sum()
    refused = table.meta["motion_refused"]
    assert refused["contact"] + refused["unproven"] == up.sum()
    # dense re-sampling: K samples, at most D / (K - 1) of travel apart
    K = 81
    D = 2.0 * max(m * (n + 1) for m, n in zip(table.meta["motion_margins"], table.meta["motion_samples"]))
    clear = Clearance(twin)
    Q = grid.q(np.arange(grid.n_states))
    t = np.linspace(0.0, 1.0, K)[:, None]
    strides = grid.strides()

    def along(s, j):
        return Q[s] + t * (Q[s + strides[j]] - Q[s])

    moves = [(s, j) for j in range(3) for s in np.flatnonzero(up[:, j])]
    for s, j in moves[:30]:
        assert clear(along(s, j), 0.01).min() < MIN_GAP_M + D / (K - 1)
    near = 0
    for j in range(3):
        s = np.flatnonzero(~up[:, j] & (grid.decode(np.arange(grid.n_states))[:, j] < grid.bins[j] - 1))
        s = s[~col[s] & ~col[s + strides[j]]]
        s = s[clear(Q[s], 0.03) < 0.03][:20]               # free moves that start near something
        for x in s:
            assert clear(along(x, j), 0.01).min() > 0
        near += len(s)
    assert near >= 20
    if bins == (9, 7, 8):
        assert max(table.meta["motion_samples"]) > 0       # interior samples were proven too
