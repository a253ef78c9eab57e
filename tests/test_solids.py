"""Solids (issue 26): a closed mesh is a solid and everything below the ground plane is solid,
for the twin's state verdicts, its clearance and the table fill, compared with an independent
check (tests/_independent.py: the URDF's shapes by numpy forward kinematics, inside tests by
trimesh or a plane) on both built-in arms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtwin.errors import ArmtwinError
from armtwin.twin.solid import SolidMesh, mesh_topology

from _independent import IndependentArm, dense_moves

ROBOTS = ("hebi-rrr", "makeblock-rrp")
#: per robot: a solid block and a torus-shaped housing the links pass deep through, a fixture
#: (centre, extents) whose faces pass through the gaps between the arm's links so that whole
#: links lie inside it without crossing a face, a pedestal holding the fixed base (for
#: makeblock-rrp without touching a moving link), and a table plane some states reach below
PLACES = {
    "hebi-rrr": {"block": ([0.28, 0.0, 0.10], 0.22), "housing": ([0.0, 0.0, 0.09], 0.30, 0.06),
                 "fixture": ([0.0, 0.0, 0.37], [0.9, 0.9, 0.6]), "pedestal": ([0.0, 0.0, 0.0], [0.2, 0.2, 0.0899]),
                 "ground-low": -0.05},
    "makeblock-rrp": {"block": ([0.17, 0.0, 0.0], 0.10), "housing": ([0.0, 0.0, 0.0], 0.16, 0.04),
                      "fixture": ([0.24, 0.0, -0.06], [0.4, 0.3, 0.28]),
                      "pedestal": ([0.0, 0.0, -0.06], [0.066, 0.066, 0.13]), "ground-low": -0.06},
}
BLOCK_RPY = [0.3, -0.2, 0.5]
SCENES = ("enclosure", "block", "housing", "fixture", "pedestal", "ground-0.30", "ground-1.0", "ground-low")
#: scenes where every state of both arms overlaps the solid
EVERYWHERE = ("enclosure", "fixture", "pedestal", "ground-0.30", "ground-1.0")


def _rpy_matrix(rpy) -> np.ndarray:
    """URDF / scene convention: fixed-axis roll about x, then pitch about y, then yaw about z."""
    r, p, y = rpy
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def make_scene(robot: str, kind: str, folder):
    """(scene, the solid as a world-frame trimesh or None, the ground z or None)."""
    import trimesh

    from armtwin.twin import load_scene

    place = PLACES[robot]
    lines = [f'name = "{kind}"']
    mesh = ground = None
    if kind.startswith("ground"):
        ground = place["ground-low"] if kind == "ground-low" else float(kind.split("-")[1])
        lines += ["[ground]", f"z = {ground}"]
    else:
        if kind == "enclosure":
            local, pos, rpy = trimesh.creation.box(extents=(2.0, 2.0, 2.0)), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        elif kind == "block":
            pos, size = place["block"]
            local, rpy = trimesh.creation.box(extents=(size, size, size)), BLOCK_RPY
        elif kind in ("fixture", "pedestal"):
            pos, extents = place[kind]
            local, rpy = trimesh.creation.box(extents=extents), [0.0, 0.0, 0.0]
        else:
            pos, major, minor = place["housing"]
            local, rpy = trimesh.creation.torus(major, minor, major_sections=48, minor_sections=16), [0.0, 0.0, 0.0]
        local.export(folder / f"{kind}.stl")
        lines += ["[[obstacle]]", f'name = "{kind}"', 'shape = "mesh"', f'file = "{kind}.stl"',
                  f"position = {list(pos)}", f"rpy = {list(rpy)}"]
        mesh = local.copy()
        mesh.apply_transform(np.block([[_rpy_matrix(rpy), np.asarray(pos, float)[:, None]], [np.zeros((1, 3)), 1.0]]))
    (folder / f"{kind}.toml").write_text("\n".join(lines) + "\n")
    return load_scene(str(folder / f"{kind}.toml")), mesh, ground


def independent_hits(arm, Q, mesh, ground) -> np.ndarray:
    """(N,) states the independent check calls colliding beyond doubt."""
    return arm.deep_inside(Q, mesh) if mesh is not None else arm.below(Q, ground)


# ---------------------------------------------------------------------- the inside test (numpy)
def _meshes():
    import trimesh

    cut = trimesh.creation.box(extents=(1.0, 1.0, 1.0)).difference(trimesh.creation.box(extents=(0.4, 0.4, 2.0)))
    return {"box": trimesh.creation.box(extents=(0.6, 0.4, 0.3)), "sphere": trimesh.creation.icosphere(2, 0.3),
            "torus": trimesh.creation.torus(0.3, 0.1), "prism": trimesh.creation.cylinder(0.2, 0.5, sections=7),
            "tube": cut}


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(["box", "sphere", "torus", "prism", "tube"]), seed=st.integers(0, 2**31 - 1),
       inverted=st.booleans())
def test_inside_test_agrees_with_trimesh(name, seed, inverted):
    """The parity test equals trimesh's ray test on closed meshes (placed anywhere, either
    orientation) except within a hair of the surface."""
    import trimesh

    rng = np.random.default_rng(seed)
    mesh = _meshes()[name]
    R = trimesh.transformations.random_rotation_matrix(rng.random(3))
    R[:3, 3] = rng.uniform(-2, 2, 3)
    mesh.apply_transform(R)
    if inverted:
        mesh.invert()
    solid = SolidMesh(mesh.vertices, mesh.faces)
    lo, hi = mesh.bounds
    P = rng.uniform(lo - 0.1, hi + 0.1, size=(3000, 3))
    mine, theirs = solid.contains(P), mesh.contains(P)
    assert 0 < theirs.sum() < len(P)
    differ = np.flatnonzero(mine != theirs)
    if len(differ):
        assert np.abs(trimesh.proximity.signed_distance(mesh, P[differ])).max() < 1e-6


def test_rays_through_edges_and_vertices_count_once():
    """Points whose upward ray runs exactly through a mesh's edges or vertices (a cube's diagonal
    at the origin, every vertex column of a sphere) are classified right."""
    import trimesh

    cube = trimesh.creation.box(extents=(0.6, 0.6, 0.6))
    z = np.linspace(-0.29, 0.29, 59)
    for x, y in ((0.0, 0.0), (0.3 - 1e-9, 0.0), (-0.3 + 1e-9, 0.3 - 1e-9), (0.1, -0.1)):
        pts = np.column_stack([np.full_like(z, x), np.full_like(z, y), z])
        assert SolidMesh(cube.vertices, cube.faces).contains(pts).all()
        assert not SolidMesh(cube.vertices, cube.faces).contains(pts + [0, 0, 0.62]).any()
    sphere = trimesh.creation.icosphere(2, 0.5)
    solid = SolidMesh(sphere.vertices, sphere.faces)
    v = sphere.vertices[np.abs(sphere.vertices[:, 2]) < 0.45]
    for frac in (0.0, 0.5, -0.7):
        depth = frac * np.sqrt(np.maximum(0.25 - v[:, 0] ** 2 - v[:, 1] ** 2, 0.0)) * 0.9
        pts = np.column_stack([v[:, 0] * 0.999, v[:, 1] * 0.999, depth])
        assert solid.contains(pts).all()


def test_topology_tells_solids_from_surfaces():
    import trimesh

    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    assert mesh_topology(cube.vertices, cube.faces).closed
    # an STL repeats every vertex per face: merged, it is the same closed mesh
    tri = cube.vertices[cube.faces].reshape(-1, 3)
    assert mesh_topology(tri, np.arange(len(tri)).reshape(-1, 3)).closed
    sheet = mesh_topology(cube.vertices, cube.faces[1:])
    assert not sheet.closed and sheet.open_edges == 3 and "surface" in sheet.describe()
    two = np.vstack([cube.vertices, cube.vertices + [1.0, 1.0, 0.0]])
    joined = mesh_topology(two, np.vstack([cube.faces, cube.faces + 8]))    # sharing one edge
    assert not joined.closed and joined.nonmanifold_edges == 1
    with pytest.raises(ValueError, match="closed mesh"):
        SolidMesh(cube.vertices, cube.faces[1:])


# ---------------------------------------------------------------------- the twin's verdicts
@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind", SCENES)
def test_state_verdicts_and_clearance_match_the_independent_check(make_twin, tmp_path, robot, kind):
    """Every state the independent check puts deep inside a solid mesh or below the ground
    collides in the twin's every verdict, with a clearance that is not positive."""
    from armtwin.twin.clearance import Clearance
    from armtwin.urdf import load_robot

    ps = load_robot(robot)
    scene, mesh, ground = make_scene(robot, kind, tmp_path)
    twin = make_twin(ps, scene)
    arm = IndependentArm(ps)
    Q = np.random.default_rng(7).uniform(ps.lower, ps.upper, size=(400, 3))
    hit = independent_hits(arm, Q, mesh, ground)
    assert hit.sum() >= 20, "the scene must put some states deep inside"
    col = twin.check_batch(Q)[0]
    assert np.array_equal(col, twin.collides_unchecked(Q))
    assert col[hit].all(), f"{int((hit & ~col).sum())} states inside the solid are called free"
    rows = np.flatnonzero(hit)[:12]
    assert all(twin.in_collision(q) for q in Q[rows])
    assert all(twin.clearance(q) <= 0.0 for q in Q[rows])
    assert np.all(Clearance(twin)(Q[hit], 0.05) <= 0.0)
    assert all(kind in {n for p in twin.contacts(q) for n in p} or ground is not None for q in Q[rows])
    if kind not in EVERYWHERE:
        assert (~col).sum() >= 20                         # and it is not everything
    if ground is not None:                                # no contact with a ground the arm is above
        clear = np.flatnonzero(arm.above(Q, ground))[:20]
        assert all("ground" not in {n for p in twin.contacts(q) for n in p} for q in Q[clear])


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_mesh_block_collides_wherever_the_same_box_primitive_does(make_twin, tmp_path, robot):
    """PyBullet's box primitive is a solid of its own: the closed mesh of the same box collides
    at least where it does, and more only within PyBullet's 1 mm rounding of the box's edges."""
    from armtwin.twin import load_scene
    from armtwin.urdf import load_robot

    ps = load_robot(robot)
    scene, _, _ = make_scene(robot, "block", tmp_path)
    pos, size = PLACES[robot]["block"]
    (tmp_path / "box.toml").write_text(f'[[obstacle]]\nname = "block"\nshape = "box"\nsize = {[size] * 3}\n'
                                       f"position = {pos}\nrpy = {BLOCK_RPY}\n")
    Q = np.random.default_rng(3).uniform(ps.lower, ps.upper, size=(500, 3))
    mesh_col = make_twin(ps, scene).check_batch(Q)[0]
    box = make_twin(ps, load_scene(str(tmp_path / "box.toml")))
    box_col = box.check_batch(Q)[0]
    assert box_col.sum() > 50
    assert not (box_col & ~mesh_col).any()
    assert all(box.clearance(q) < 2e-3 for q in Q[mesh_col & ~box_col])


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_held_object_inside_a_solid_collides(make_twin, tmp_path, robot):
    """A held sphere wholly inside a closed mesh touches none of its faces and still collides."""
    import trimesh

    from armtwin.twin import load_scene
    from armtwin.urdf import load_robot

    ps = load_robot(robot)
    q = ps.home
    trimesh.creation.icosphere(3, 0.05).export(tmp_path / "ball.stl")
    (tmp_path / "s.toml").write_text(f'[[obstacle]]\nname = "ball"\nshape = "mesh"\nfile = "ball.stl"\n'
                                     f"position = {ps.tcp(q).tolist()}\n")
    twin = make_twin(ps, load_scene(str(tmp_path / "s.toml")))
    assert ("ball", "held") not in twin.contacts(q)
    twin.set_held(0.01)
    assert ("ball", "held") in twin.contacts(q)
    assert twin.check_batch(q[None])[0][0] and twin.collides_unchecked(q[None])[0]
    assert twin.clearance(q) <= -0.01


# ---------------------------------------------------------------------- the table fill
@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind", SCENES)
def test_table_states_and_moves_match_the_independent_check(make_twin, tmp_path, robot, kind):
    """The table (both fill strategies: rotational for hebi-rrr, generic for makeblock-rrp) calls
    every state inside a solid colliding, and no move it calls free enters a solid anywhere
    along it (dense samples, independent check)."""
    from armtwin.rl import Grid
    from armtwin.rl.table import build_table
    from armtwin.urdf import load_robot

    ps = load_robot(robot)
    scene, mesh, ground = make_scene(robot, kind, tmp_path)
    twin = make_twin(ps, scene)
    grid = Grid.for_robot(ps, (8, 7, 7))
    table = build_table(twin, grid, cache_dir=False, workers=1)
    assert table.meta["plane_symmetry"] is (robot == "hebi-rrr")
    Q = grid.q(np.arange(grid.n_states))
    assert np.array_equal(table.collides, twin.check_batch(Q)[0])
    arm = IndependentArm(ps)
    hit = independent_hits(arm, Q, mesh, ground)
    assert hit.any() and table.collides[hit].all()
    moves, samples = dense_moves(table, grid, moves=400, samples=13, rng=np.random.default_rng(0))
    if kind in EVERYWHERE:
        assert table.collides.all() and len(moves) == 0       # every state and move is in the solid
        return
    assert len(moves) > 50
    inside = independent_hits(arm, samples.reshape(-1, 3), mesh, ground).reshape(len(moves), -1)
    assert not inside.any(), f"{int(inside.any(axis=1).sum())} free moves pass through the solid"


# ---------------------------------------------------------------------- ground, points, check
@pytest.mark.parametrize("robot", ROBOTS)
def test_the_bounds_engine_sees_the_ground_as_a_half_space(make_twin, robot):
    from armtwin.twin import parse_scene
    from armtwin.twin.distance import signed_distance
    from armtwin.twin.geometry import scene_bodies
    from armtwin.urdf import load_robot

    twin = make_twin(load_robot(robot), parse_scene("[ground]\nz = 0.3\n"))
    ground = next(b for b in scene_bodies(twin, ground=True) if b.name == "ground")
    assert ground.solid is not None
    depth = np.array([1e-3, 0.3, 1.0, 20.0])
    pts = np.column_stack([np.linspace(-20, 20, 4), np.linspace(15, -15, 4), 0.3 - depth])
    sd = np.array([signed_distance(ground.solid, p[None])[0] for p in pts])
    np.testing.assert_allclose(sd, -depth, atol=1e-9)


def test_point_distances_are_negative_inside_solids(make_twin, tmp_path):
    import trimesh

    from armtwin.twin import load_scene
    from armtwin.twin.probe import point_distances
    from armtwin.urdf import load_robot

    trimesh.creation.box(extents=(0.2, 0.2, 0.2)).export(tmp_path / "cube.stl")
    m = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    m.faces = m.faces[:-2]
    m.export(tmp_path / "sheet.stl")
    (tmp_path / "s.toml").write_text('[ground]\nz = 0.1\n[[obstacle]]\nname = "cube"\nshape = "mesh"\n'
                                     'file = "cube.stl"\nposition = [0.3, 0.0, 0.3]\n[[obstacle]]\nname = "sheet"\n'
                                     'shape = "mesh"\nfile = "sheet.stl"\nposition = [-0.3, 0.0, 0.3]\n')
    twin = make_twin(load_robot("hebi-rrr"), load_scene(str(tmp_path / "s.toml")))
    d = point_distances(twin, [0.33, 0.0, 0.3])
    assert d["cube"] == pytest.approx(-0.07, abs=1e-4)
    assert d["ground"] == pytest.approx(0.2, abs=1e-4)
    assert d["sheet"] > 0.4                     # an open mesh: a surface, far away
    assert point_distances(twin, [-0.3, 0.0, 0.3])["sheet"] > 0.0     # inside a surface is outside
    assert point_distances(twin, [0.0, 0.5, -0.2])["ground"] == pytest.approx(-0.3, abs=1e-4)
    from armtwin.rl.targets import check_target

    with pytest.raises(ArmtwinError, match="inside obstacle 'cube'"):
        check_target(twin, [0.33, 0.0, 0.3])


def test_check_says_which_obstacles_are_solids(tmp_path, capsys):
    import trimesh

    from armtwin.cli import main

    trimesh.creation.box(extents=(2.0, 2.0, 2.0)).export(tmp_path / "shell.stl")
    m = trimesh.creation.box(extents=(0.2, 0.2, 0.01))
    m.faces = m.faces[:-2]
    m.export(tmp_path / "sheet.stl")
    (tmp_path / "s.toml").write_text('[ground]\nz = 0.3\n[[obstacle]]\nname = "shell"\nshape = "mesh"\n'
                                     'file = "shell.stl"\nposition = [0, 0, 0]\n[[obstacle]]\nname = "sheet"\n'
                                     'shape = "mesh"\nfile = "sheet.stl"\nposition = [0.3, 0, 0.5]\n')
    assert main(["check", "hebi-rrr", "--scene", str(tmp_path / "s.toml"), "--samples", "50"]) == 1
    out = capsys.readouterr().out
    assert "[FAIL] home pose is collision-free" in out and "check FAILED" in out
    assert "shell: closed mesh of 12 faces: a solid" in out
    assert "sheet: open mesh of 10 faces (4 open edges): a surface" in out
    assert "everything below z = 0.3 m is solid" in out and "the base is mounted through it" in out


ARM1 = """<?xml version="1.0"?>
<robot name="arm1">
  <link name="base"><collision><geometry><box size="0.02 0.02 0.02"/></geometry></collision></link>
  <link name="arm"><collision><geometry><mesh filename="far.stl"/></geometry></collision></link>
  <link name="tip"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <origin xyz="0 0 0.1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="arm"/><child link="tip"/><origin xyz="0.3 0 0"/></joint>
</robot>
"""


def test_a_mesh_link_wholly_inside_a_solid_collides(tmp_path):
    """A link's mesh whose own origin lies far from its geometry (here 0.3 m away): wholly inside
    a solid it touches no face, and its origin is outside the solid; a point of the mesh itself
    is tested, so the state collides (at yaw 0) and is free where the link is out of the solid."""
    import trimesh

    from armtwin.twin import Twin, load_scene
    from armtwin.urdf import load_robot

    far = trimesh.creation.box((0.04, 0.04, 0.04))
    far.apply_translation((0.3, 0.0, 0.0))
    far.export(tmp_path / "far.stl")
    (tmp_path / "arm1.urdf").write_text(ARM1)
    trimesh.creation.box((0.2, 0.2, 0.2)).export(tmp_path / "block.stl")
    (tmp_path / "scene.toml").write_text('[[obstacle]]\nname = "block"\nshape = "mesh"\nfile = "block.stl"\n'
                                         "position = [0.3, 0.0, 0.1]\n")
    robot = load_robot(str(tmp_path / "arm1.urdf"))
    with Twin(robot, load_scene(str(tmp_path / "scene.toml"))) as twin:
        assert "a solid" in twin.obstacle_kinds()["block"]
        assert twin.in_collision([0.0]) and "block" in {n for p in twin.contacts([0.0]) for n in p}
        assert not twin.in_collision([np.pi / 2])
