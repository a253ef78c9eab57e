"""The twin side of the lattice search in PyBullet DIRECT mode: the voxel occupancy of a scene,
collision verdicts of any model's body, and planning on a real 7-joint arm and both built-in
robots (paths re-checked densely, the exact final approach within 0.5 mm)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from armtwin.rl.ik import IK_TOLERANCE_M, ik_branches
from armtwin.rl.lattice import JointGoals, Lattice, LazyChecks, plan_lattice, shortcut
from armtwin.rl.lattice_heuristics import VoxelField, joint_heuristic, max_heuristic, reach_box, tcp_rates, \
    workspace_heuristic
from armtwin.twin import disconnect_client, load_scene, new_direct_client, parse_scene
from armtwin.twin.model_collision import ModelCollision
from armtwin.twin.voxels import scene_occupancy
from armtwin.urdf import load_robot, load_urdf

from _arms import external_urdf

SCENE = """
name = "shapes"
[ground]
z = 0.0
[[obstacle]]
name = "crate"
shape = "box"
size = [0.2, 0.12, 0.16]
position = [0.3, 0.0, 0.2]
rpy = [0.0, 0.0, 0.5]
[[obstacle]]
name = "ball"
shape = "sphere"
radius = 0.07
position = [-0.2, 0.2, 0.3]
[[obstacle]]
name = "drum"
shape = "cylinder"
radius = 0.06
length = 0.2
position = [0.0, -0.3, 0.25]
"""

BOX_SCENE = """
name = "box-between"
[ground]
z = 0.0
[[obstacle]]
name = "box"
shape = "box"
size = [0.2, 0.6, 0.5]
position = [0.55, 0.0, 0.25]
"""


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def inside(P):
    """Exact membership of points in SCENE's obstacles."""
    local = (P - [0.3, 0.0, 0.2]) @ _rz(0.5)
    crate = np.all(np.abs(local) <= [0.1, 0.06, 0.08], axis=-1)
    ball = np.linalg.norm(P - [-0.2, 0.2, 0.3], axis=-1) <= 0.07
    d = P - [0.0, -0.3, 0.25]
    drum = (np.linalg.norm(d[..., :2], axis=-1) <= 0.06) & (np.abs(d[..., 2]) <= 0.1)
    return crate | ball | drum


def corners(origin, r, idx):
    base = origin + idx * r
    offs = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float) * r
    return base[:, None, :] + offs[None]


def test_conservative_voxels_lie_inside_and_inflated_ones_cover(bullet_client):
    scene = parse_scene(SCENE)
    r = 0.02
    occ, origin = scene_occupancy(scene, [-0.5, -0.5, -0.09], [0.5, 0.5, 0.5], r, client=bullet_client)
    wide, _ = scene_occupancy(scene, [-0.5, -0.5, -0.09], [0.5, 0.5, 0.5], r, client=bullet_client, conservative=False)
    z_top = origin[2] + (np.arange(occ.shape[2]) + 1) * r
    z_bottom = z_top - r
    above = np.flatnonzero(z_bottom >= 0.0)
    # the ground: wholly below it is occupied in both, any voxel reaching above it only when inflated
    assert occ[:, :, z_top < 0].all() and wide[:, :, z_bottom < 0].all()
    assert (z_bottom < 0).sum() == (z_top < 0).sum() + 1               # the layer across the ground
    assert not occ[:, :, (z_bottom < 0) & (z_top > 0)].any()
    sub, sub_w = occ[:, :, above], wide[:, :, above]
    idx = np.argwhere(sub) + [0, 0, above[0]]
    assert len(idx) > 50
    assert np.all(inside(corners(origin, r, idx)))           # every corner of every occupied voxel is inside
    assert np.all(sub_w[sub])                                 # conservative within inflated
    # every voxel whose centre is inside an obstacle is occupied once inflated, and none far away
    C = origin + (np.argwhere(np.ones(occ.shape, bool)) + 0.5) * r
    centre_in = inside(C).reshape(occ.shape)
    assert np.all(wide[centre_in])
    assert wide[:, :, above].sum() > 2 * sub.sum()
    assert not wide[0, 0, above].any()


def test_a_mesh_obstacle_blocks_only_its_inside(bullet_client, tmp_path):
    mesh = trimesh.creation.box((0.16, 0.16, 0.16))
    mesh.export(tmp_path / "cube.stl")
    (tmp_path / "s.toml").write_text('name = "m"\n[[obstacle]]\nname = "cube"\nshape = "mesh"\nfile = "cube.stl"\n'
                                     'position = [0.1, 0.0, 0.2]\n')
    scene = load_scene(str(tmp_path / "s.toml"))
    r = 0.02
    occ, origin = scene_occupancy(scene, [-0.2, -0.2, 0.0], [0.4, 0.2, 0.4], r, client=bullet_client)
    idx = np.argwhere(occ)
    assert len(idx) > 8
    pts = corners(origin, r, idx)
    assert np.all(np.abs(pts - [0.1, 0.0, 0.2]) <= 0.08 + 1e-9)


def test_any_model_body_collides_like_the_twin(make_twin):
    """ModelCollision on a family model: the same verdicts as the family Twin, state by state."""
    ps = load_robot("hebi-rrr")
    twin = make_twin(ps, "default")
    Q = np.random.default_rng(4).uniform(ps.lower, ps.upper, (150, 3))
    expected = [twin.in_collision(q) for q in Q]
    cid = new_direct_client()
    try:
        mc = ModelCollision(ps.model(), twin.scene, cid, params=ps)
        got = [mc.collides(q) for q in Q]
    finally:
        disconnect_client(cid)
    assert 10 < sum(expected) < 140
    assert got == expected


def dense_collisions(collides, path, step=0.01):
    """States along a piecewise-straight joint path at most ``step`` (rad) apart that collide."""
    bad = 0
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        bad += sum(collides(a + (b - a) * t) for t in np.linspace(0.0, 1.0, n + 1))
    return bad


def sampled_move_free(collides, resolution):
    def move_free(a, b):
        n = int(np.ceil(np.linalg.norm(b - a) / resolution))
        return not any(collides(a + (b - a) * (i / n)) for i in range(1, n))
    return move_free


def test_a_seven_joint_arm_plans_around_a_box(bullet_client):
    model = load_urdf(external_urdf("kuka"))
    scene = parse_scene(BOX_SCENE)
    mc = ModelCollision(model, scene, bullet_client)
    try:
        home = np.zeros(7)
        assert not mc.collides(home)
        move_free = sampled_move_free(mc.collides, 0.03)
        rng = np.random.default_rng(11)
        while True:                              # a free goal behind the box, not in a straight line from home
            q = rng.uniform(model.lower, model.upper)
            x = model.tcp(q)
            if x[0] > 0.6 and x[2] > 0.05 and not mc.collides(q) and not move_free(home, q):
                break
        branches = ik_branches(model, x)
        free = branches.q[[not mc.collides(qb) for qb in branches.q]]
        assert len(free) >= 1
        lattice = Lattice(model.lower, model.upper, 24)
        lo, hi = reach_box(model)
        occ, origin = scene_occupancy(scene, lo, hi, 0.05, client=bullet_client)
        field = VoxelField(occ, origin, 0.05, x)
        h = max_heuristic(joint_heuristic(free), workspace_heuristic(model.tcp, field, tcp_rates(model)))
        runs = [plan_lattice(lattice, home, JointGoals(free), checks=LazyChecks(lambda q: not mc.collides(q), move_free),
                             heuristic=h, max_expansions=3000) for _ in range(2)]
        res = runs[0]
        assert np.array_equal(res.q, runs[1].q)                       # deterministic
        assert np.linalg.norm(model.tcp(res.q[-1]) - x) <= IK_TOLERANCE_M
        assert np.array_equal(res.q[0], home) and np.all(model.within_limits(res.q))
        assert dense_collisions(mc.collides, res.q) == 0
        short = shortcut(res.q, move_free)
        assert dense_collisions(mc.collides, short) == 0 and np.array_equal(short[-1], res.q[-1])
    finally:
        mc.remove()


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_built_in_robots_plan_on_the_lattice_in_their_default_scene(robot, make_twin, bullet_client):
    ps = load_robot(robot)
    twin = make_twin(ps, "default")
    model = ps.model()
    move_free = sampled_move_free(twin.in_collision, 0.02)
    rng = np.random.default_rng(2)
    for _ in range(3):
        while True:
            q = rng.uniform(ps.lower, ps.upper)
            if not twin.in_collision(q):
                break
        x = model.tcp(q)
        branches = ik_branches(model, x)
        free = branches.q[[not twin.in_collision(qb) for qb in branches.q]]
        lattice = Lattice(ps.lower, ps.upper, 24)
        res = plan_lattice(lattice, ps.home, JointGoals(free), lambda q: not twin.in_collision(q), move_free,
                           max_expansions=20_000)
        assert np.linalg.norm(twin.tcp(res.q[-1]) - x) <= IK_TOLERANCE_M
        assert dense_collisions(twin.in_collision, res.q, step=0.005) == 0
