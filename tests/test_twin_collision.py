"""Collision queries of the twin (PyBullet DIRECT, one session client)."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.twin import Scene, Twin, load_scene, parse_scene
from armtwin.twin.selftest import self_test
from armtwin.errors import ArmtwinError
from armtwin.urdf import load_robot

HEBI = load_robot("hebi-rrr")
MAKEBLOCK = load_robot("makeblock-rrp")


def box_scene(position, size=(0.05, 0.05, 0.05), ground=None):
    text = f"""
name = "one-box"
{'' if ground is None else f'[ground]{chr(10)}z = {ground}'}
[[obstacle]]
name = "box"
shape = "box"
size = {[float(v) for v in size]}
position = {[float(v) for v in position]}
"""
    return parse_scene(text)


@pytest.mark.parametrize("ps", [HEBI, MAKEBLOCK], ids=lambda p: p.name)
def test_self_test_passes_on_default_scene(ps, make_twin):
    results = self_test(make_twin(ps, "default"), samples=500)
    assert all(r.ok for r in results), [r for r in results if not r.ok]


def test_obstacle_at_the_tcp_collides_and_moving_away_clears(make_twin):
    q = np.array([0.0, 0.0, 0.0])
    twin = make_twin(HEBI, box_scene(HEBI.tcp(q)))
    assert twin.contacts(q) == [("box", "tcp")]
    assert twin.clearance(q) < 0
    free = np.array([1.5, 0.0, 0.0])
    # stale contacts: the twin must not report the previous state's contact
    assert twin.contacts(free) == []
    assert twin.clearance(free) > 0.01
    assert twin.in_collision(q)


def test_self_collision_when_reaching_down_past_the_base(make_twin):
    twin = make_twin(HEBI)
    assert twin.contacts([0.0, -0.45, 0.0]) == [("base_link", "link2")]
    assert twin.contacts([0.0, -0.2, 0.0]) == []


def test_allowed_pairs_are_never_reported(make_twin, rng):
    twin = make_twin(HEBI, "default")
    Q = rng.uniform(HEBI.lower, HEBI.upper, size=(400, 3))
    for q in Q[:150]:
        for pair in twin.contacts(q):
            assert pair not in twin.allowed_pairs
    assert ("base_link", "ground") in twin.allowed_pairs
    assert ("link1", "link2") in twin.allowed_pairs


def test_rrr_self_collision_does_not_depend_on_joint1(make_twin, rng):
    twin = make_twin(HEBI)
    Q = rng.uniform(HEBI.lower, HEBI.upper, size=(300, 3))
    base, _ = twin.check_batch(Q)
    turned = Q.copy()
    turned[:, 0] = rng.uniform(HEBI.lower[0], HEBI.upper[0], size=len(Q))
    again, _ = twin.check_batch(turned)
    assert base.any() and not base.all()
    np.testing.assert_array_equal(base, again)


def test_check_batch_matches_single_queries(make_twin, rng):
    twin = make_twin(MAKEBLOCK, "default")
    Q = rng.uniform(MAKEBLOCK.lower, MAKEBLOCK.upper, size=(200, 3))
    collides, tcp = twin.check_batch(Q)
    assert [twin.in_collision(q) for q in Q] == collides.tolist()
    np.testing.assert_allclose(tcp, np.array([twin.tcp(q) for q in Q]), atol=0)


def test_twin_refuses_states_outside_limits(make_twin):
    twin = make_twin(HEBI)
    with pytest.raises(ArmtwinError, match="joint 3 = 2.6 rad is outside"):
        twin.set_q([0, 0, 2.6])
    with pytest.raises(ArmtwinError, match="joint state 1"):
        twin.check_batch([[0, 0, 0], [0, 9, 0]])


def test_held_object_collides_with_obstacles_only(make_twin):
    q = np.array([0.0, 0.0, 0.0])
    tcp = HEBI.tcp(q)
    twin = make_twin(HEBI, box_scene(tcp + [0.0, 0.0, 0.06], size=(0.03, 0.03, 0.03)))
    assert not twin.in_collision(q)
    twin.set_held(0.05)
    assert ("box", "held") in twin.contacts(q)
    collides, _ = twin.check_batch(np.array([q, [1.0, 0.0, 0.0]]))
    assert collides.tolist() == [True, False]
    twin.set_held(None)
    assert not twin.in_collision(q)


def test_two_twins_in_one_process_are_independent():
    with Twin(HEBI, box_scene(HEBI.tcp([0, 0, 0]))) as a, Twin(HEBI, None) as b:
        assert a.client != b.client
        assert a.in_collision([0, 0, 0])
        assert not b.in_collision([0, 0, 0])


def test_mesh_obstacle_loaded_with_trimesh(make_twin, tmp_path):
    import trimesh

    trimesh.creation.box(extents=(0.06, 0.06, 0.06)).export(tmp_path / "cube.stl")
    tcp = HEBI.tcp([0, 0, 0])
    (tmp_path / "scene.toml").write_text(
        f'[[obstacle]]\nname = "cube"\nshape = "mesh"\nfile = "cube.stl"\nposition = {tcp.tolist()}\n'
    )
    scene = load_scene(str(tmp_path / "scene.toml"))
    twin = make_twin(HEBI, scene)
    assert ("cube", "tcp") in twin.contacts([0, 0, 0])
    assert not twin.in_collision([1.5, 0.0, 0.0])


@pytest.mark.parametrize(
    "text,message",
    [
        ('[[obstacle]]\nshape = "box"\nsize = [0.1, 0, 0.1]\nposition = [0, 0, 0]', "size must be > 0"),
        ('[[obstacle]]\nshape = "sphere"\nradius = -1\nposition = [0, 0, 0]', "radius must be > 0"),
        ('[[obstacle]]\nshape = "cone"\nposition = [0, 0, 0]', "shape must be one of"),
        ('[[obstacle]]\nshape = "box"\nsize = [1, 1, 1]', "missing key 'position'"),
        ('[[obstacle]]\nshape = "box"\nsize = [1, 1, 1]\nposition = [0, 0]', "position must be a list of 3"),
        ('[[obstacle]]\nshape = "mesh"\nfile = "missing.stl"\nposition = [0, 0, 0]', "not found"),
        ("[ground]\nz = 0\nheight = 1", "takes one key"),
        ("colour = 1", "unknown key 'colour'"),
    ],
)
def test_bad_scene_files(text, message, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ArmtwinError, match=message):
        load_scene(str(path))


def test_scene_names_and_hash():
    a = load_scene("default", family="rrr")
    assert a.name == "default-rrr" and len(a.obstacles) == 2 and a.ground_z == 0.0
    assert load_scene("default", family="rrp").hash() != a.hash()
    assert load_scene(None) == Scene()
    with pytest.raises(ArmtwinError, match="unknown scene 'kitchen'"):
        load_scene("kitchen")


def test_render_draws_the_arm_and_marks_collisions_red(make_twin):
    twin = make_twin(HEBI, None)
    free = twin.render([0, 0.3, -0.3], width=160, height=120)
    assert free.shape == (120, 160, 3) and free.dtype == np.uint8
    empty_like = np.median(free.reshape(-1, 3), axis=0)
    assert (np.abs(free.astype(int) - empty_like).sum(axis=2) > 60).mean() > 0.01
    folded = twin.render([0.0, -0.45, 0.0], width=160, height=120)
    red = (folded[:, :, 0] > 180) & (folded[:, :, 1] < 60) & (folded[:, :, 2] < 60)
    assert red.sum() > 20
    red_free = (free[:, :, 0] > 180) & (free[:, :, 1] < 60) & (free[:, :, 2] < 60)
    assert red_free.sum() == 0


def test_markers_are_drawn_but_never_collide(make_twin):
    twin = make_twin(HEBI, None)
    q = np.array([0.0, 0.0, 0.0])
    before = twin.render(q, width=160, height=120)
    marker = twin.add_marker(HEBI.tcp(q), radius=0.03, rgba=(0.0, 1.0, 0.0, 1.0))
    assert not twin.in_collision(q)
    after = twin.render(q, width=160, height=120)
    assert (np.abs(after.astype(int) - before).sum(axis=2) > 0).sum() > 20
    twin.remove_marker(marker)
    np.testing.assert_array_equal(twin.render(q, width=160, height=120), before)


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_overlay_points_are_discs_in_sight_and_rings_when_hidden(make_twin, robot):
    """``render(points=...)``: a point in open air is a filled disc; a point inside an obstacle
    (its surface is nearer the camera) is a ring, so a target behind the arm or a post still shows."""
    from armtwin.twin.camera import fit_camera

    ps = load_robot(robot)
    scene = load_scene("default", ps.family.name)
    twin = make_twin(ps, scene)
    inside = np.asarray(max(scene.obstacles, key=lambda ob: ob.position[2]).position, dtype=float)
    in_air = inside + [0.0, 0.0, 0.4]                       # above every obstacle and the arm
    magenta = (1.0, 0.0, 1.0)
    cam = fit_camera(np.vstack([inside, in_air, twin.tcp(ps.home)]), 240, 180)
    plain = twin.render(ps.home, width=240, height=180, highlight=False, camera=cam)

    def blob(xyz):
        img = twin.render(ps.home, width=240, height=180, highlight=False, camera=cam,
                          points=[(xyz, 0.02, magenta)])
        mask = (img[:, :, 0] > 240) & (img[:, :, 1] < 15) & (img[:, :, 2] > 240)
        assert mask.sum() >= 8, f"no disc drawn for {xyz}"
        v, u = np.argwhere(mask).mean(axis=0).round().astype(int)
        return mask, bool(mask[v, u])

    assert not ((plain[:, :, 0] > 240) & (plain[:, :, 1] < 15) & (plain[:, :, 2] > 240)).any()
    _, centre_filled = blob(in_air)
    assert centre_filled
    _, centre_hidden = blob(inside)
    assert not centre_hidden


def test_mesh_verdicts_do_not_depend_on_the_order_of_checks(make_twin, tmp_path):
    """A concave mesh's contact manifold can miss a shallow penetration depending on the state
    checked before; the twin also asks the distance to every mesh fresh, so a state's verdict is
    the same in any order and equals PyBullet's closest-point answer."""
    import trimesh

    from armtwin.rl import Grid

    trimesh.creation.box(extents=(0.04, 0.04, 0.04)).export(tmp_path / "cube.stl")
    (tmp_path / "s.toml").write_text('[[obstacle]]\nname = "cube"\nshape = "mesh"\nfile = "cube.stl"\n'
                                     'position = [0.25, -0.25, 0.1]\n')
    ps = load_robot("hebi-rrr")
    twin = make_twin(ps, load_scene(str(tmp_path / "s.toml")))
    grid = Grid.for_robot(ps, (15, 13, 11))
    Q = grid.q(np.arange(grid.n_states))
    forward = twin.check_batch(Q)[0]
    order = np.random.default_rng(4).permutation(len(Q))
    shuffled = np.empty_like(forward)
    shuffled[order] = twin.check_batch(Q[order])[0]
    assert np.array_equal(forward, shuffled)
    assert np.array_equal(forward, twin.check_batch(Q[::-1])[0][::-1])
    assert np.array_equal(forward, twin.collides_unchecked(Q[order])[np.argsort(order)])
    into_mesh = [q for q in Q[forward] if "cube" in {n for pair in twin.contacts(q) for n in pair}]
    assert len(into_mesh) > 0                   # the mesh is hit, and the pairs name it
