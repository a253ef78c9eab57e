"""The reference table fill (any n, any geometry): its state verdicts equal a naive PyBullet loop
state by state; its motion proof is sound (every move it calls free is free when sampled
densely); its displacement bounds hold; the fast bounds engines agree with it on the built-in
robots; build_table dispatches to it where the fast engines cannot model the arm."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.rl import Grid, build_table
from armtwin.rl.derive import states_q
from armtwin.rl.fill_reference import displacement_bounds
from armtwin.twin import parse_scene
from armtwin.urdf import load_mesh, load_robot

from _arms import arm4_urdf, external_urdf, random_q
from _naive import naive_for

SCENE = parse_scene('name = "blocks"\n[ground]\nz = 0.0\n'
                    '[[obstacle]]\nname = "post"\nshape = "box"\nsize = [0.06, 0.06, 0.5]\nposition = [-0.25, 0.15, 0.25]\n'
                    '[[obstacle]]\nname = "ball"\nshape = "sphere"\nradius = 0.08\nposition = [0.1, -0.3, 0.35]\n')


@pytest.fixture(scope="module")
def arm4(tmp_path_factory):
    return arm4_urdf(tmp_path_factory.mktemp("arm4"), finger=True)


def _moves(grid, table):
    """(state, joint) of every move between free neighbours, and whether the table calls it free."""
    assert table.motion_up is not None
    strides = grid.strides()
    out = []
    idx = grid.decode(np.arange(grid.n_states))
    for j in range(grid.n_joints):
        s = np.flatnonzero(idx[:, j] < grid.bins[j] - 1)
        s = s[~table.collides[s] & ~table.collides[s + strides[j]]]
        out += [(int(v), j, not table.motion_up[v, j]) for v in s]
    return out


def _dense_free(twin, grid, moves, samples=48) -> np.ndarray:
    """Whether each move is collision-free at ``samples`` states along it (the twin's verdicts)."""
    t = np.linspace(0.0, 1.0, samples)
    out = []
    for s, j, _ in moves:
        Q = np.repeat(grid.q(s)[None], samples, axis=0)
        Q[:, j] = np.minimum(Q[:, j] + t * grid.step_size[j], grid.upper[j])
        out.append(not twin.check_batch(Q)[0].any())
    return np.array(out, dtype=bool)


@pytest.mark.parametrize("name,bins", [("arm4", 3), ("kuka3", 4)])
def test_reference_states_equal_a_naive_loop_and_its_moves_are_free(name, bins, arm4, make_twin):
    robot = load_robot(arm4, tip="tool") if name == "arm4" else load_robot(external_urdf("kuka"), tip="lbr_iiwa_link_3")
    twin = make_twin(robot, SCENE)
    grid = Grid.for_robot(robot, bins)
    table = build_table(twin, grid, cache_dir=False)
    assert table.meta["fill"] == "reference" and table.meta["joint_names"] == list(robot.joint_names)
    assert table.next_state.shape == (grid.n_states, 2 * robot.nq)
    naive = naive_for(twin)
    try:
        assert np.array_equal(table.collides, naive.verdicts(states_q(grid)))
    finally:
        naive.close()
    assert 0 < table.collides.sum() < grid.n_states
    moves = _moves(grid, table)
    free = np.array([f for _, _, f in moves])
    assert free.any()
    proven = [m for m in moves if m[2]]
    assert _dense_free(twin, grid, proven[:: max(1, len(proven) // 40)]).all()


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_the_fast_engines_agree_with_the_reference(robot, make_twin):
    ps = load_robot(robot)
    twin = make_twin(ps, "default")
    grid = Grid.for_robot(ps, 7)
    fast = build_table(twin, grid, cache_dir=False)
    ref = build_table(twin, grid, fill="reference")
    assert fast.meta["fill"] == "fast" and ref.meta["fill"] == "reference"
    assert np.array_equal(fast.collides, ref.collides)            # state verdicts: the twin's, exactly
    moves = _moves(grid, fast)
    assert ref.motion_up is not None
    both = np.array([[f, not ref.motion_up[s, j]] for s, j, f in moves])
    agree = float(np.mean(both[:, 0] == both[:, 1]))
    assert agree > 0.9, agree
    differ = [m for m, (a, b) in zip(moves, both) if a != b]        # one proof is tighter there: both sound
    assert _dense_free(twin, grid, [m for m, (a, b) in zip(moves, both) if a or b][::7] + differ[:20]).all()


def _solid_points(model, link: str) -> np.ndarray:
    """Points of a link's collision solids in its frame (corners, caps, sphere poles, mesh vertices)."""
    from armtwin.urdf.transforms import transform

    pts = []
    for g in model.link(link).collisions:
        if g.kind == "box":
            c = np.array(np.meshgrid(*[[-0.5, 0.5]] * 3)).reshape(3, -1).T * np.asarray(g.dims)
        elif g.kind == "cylinder":
            r, h = g.dims[:2]
            a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
            c = np.array([[r * np.cos(t), r * np.sin(t), z] for t in a for z in (-h / 2, h / 2)])
        elif g.kind == "sphere":
            c = np.vstack([np.eye(3), -np.eye(3)]) * g.dims[0]
        else:
            c = np.asarray(load_mesh(g).vertices)
        T = transform(g.xyz, g.rpy)
        pts.append(c @ T[:3, :3].T + T[:3, 3])
    return np.vstack(pts) if pts else np.zeros((0, 3))


@pytest.mark.parametrize("name", ["arm4", "hebi-rrr", "makeblock-rrp", "kuka"])
def test_displacement_bounds_hold_at_random_states(name, arm4):
    robot = load_robot(arm4, tip="tool") if name == "arm4" else (
        load_robot(external_urdf("kuka")) if name == "kuka" else load_robot(name))
    model = robot.model()
    step = (model.upper - model.lower) / 5
    D = displacement_bounds(model, step)
    Q = random_q(model, 40, 2)
    local = {n: _solid_points(model, n) for n in model.link_names}
    for j in range(model.nq):
        Q2 = Q.copy()
        Q2[:, j] = np.clip(Q2[:, j] + step[j], model.lower[j], model.upper[j])
        moved = 0.0
        for T1, T2 in zip(model.frames(Q), model.frames(Q2)):
            for k, n in enumerate(model.link_names):
                p = local[n]
                if len(p):
                    a = p @ T1[k, :3, :3].T + T1[k, :3, 3]
                    b = p @ T2[k, :3, :3].T + T2[k, :3, 3]
                    moved = max(moved, float(np.linalg.norm(a - b, axis=1).max()))
        assert moved <= D[j] + 1e-12, (j, moved, D[j])
        assert D[j] < 10 * max(moved, 1e-3)                        # and not uselessly loose


def test_dispatch_cache_and_errors(arm4, make_twin, tmp_path):
    robot = load_robot(arm4, tip="link3")                         # a 3-joint sub-chain with meshes
    twin = make_twin(robot)
    grid = Grid.for_robot(robot, 3)
    with pytest.raises(ArmtwinError, match="the fast table fill cannot model"):
        build_table(twin, grid, fill="fast")
    first = build_table(twin, grid, cache_dir=tmp_path)
    again = build_table(twin, grid, cache_dir=tmp_path)            # from the cache, (S, n) motion proof
    assert again.motion_up is not None and first.motion_up is not None
    assert again.meta == first.meta and np.array_equal(again.motion_up, first.motion_up)
    assert again.motion_up.shape == (grid.n_states, 3)
    assert np.allclose(again.tcp, robot.tcp(grid.q(np.arange(grid.n_states))), atol=1e-6)
    with pytest.raises(ArmtwinError, match="grid has 4 joints"):
        build_table(twin, Grid(np.zeros(4), np.ones(4) * 0.01, 2), cache_dir=False)
