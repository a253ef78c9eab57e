"""Mesh files of a URDF: the ROS resolution of package:// and relative paths, reading STL/OBJ/DAE
with their scale, clear errors, and the URDF text with absolute mesh paths for a simulator."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.urdf import load_mesh, load_urdf, resolve_mesh, urdf_with_absolute_meshes

from _arms import arm4_urdf, external_urdf


@pytest.fixture
def arm4(tmp_path) -> Path:
    return arm4_urdf(tmp_path)


def test_package_paths_resolve_upward_then_next_to_the_urdf(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    urdf = tmp_path / "ws" / "src" / "my_arm" / "urdf" / "arm.urdf"
    urdf.parent.mkdir(parents=True)
    urdf.write_text("<robot/>")
    inside = tmp_path / "ws" / "src" / "my_arm" / "meshes" / "a.stl"      # the URDF sits inside package my_arm
    sibling = tmp_path / "ws" / "other_pkg" / "meshes" / "b.obj"         # a package in a folder above
    nearby = urdf.parent / "meshes" / "c.dae"                            # rest next to the URDF
    for f in (inside, sibling, nearby):
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("x")
    assert resolve_mesh("package://my_arm/meshes/a.stl", urdf) == inside.resolve()
    assert resolve_mesh("package://other_pkg/meshes/b.obj", urdf) == sibling.resolve()
    assert resolve_mesh("package://unknown/meshes/c.dae", urdf) == nearby.resolve()
    assert resolve_mesh("meshes/c.dae", urdf) == nearby.resolve()
    assert resolve_mesh(f"file://{inside}", urdf) == inside.resolve()
    assert resolve_mesh(str(sibling), urdf) == sibling.resolve()
    ros = tmp_path / "ros"
    (ros / "ros_pkg").mkdir(parents=True)
    (ros / "ros_pkg" / "d.stl").write_text("x")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(ros))
    assert resolve_mesh("package://ros_pkg/d.stl", urdf) == (ros / "ros_pkg" / "d.stl").resolve()


@pytest.mark.parametrize("filename, message", [
    ("package://my_arm/meshes/none.stl", "mesh 'package://my_arm/meshes/none.stl' not found; looked for a folder "
                                         "'my_arm' above"),
    ("meshes/none.stl", "mesh 'meshes/none.stl' not found; looked for .*meshes/none.stl"),
    ("package://only_name", "is not package://NAME/PATH"),
    ("http://example.org/a.stl", "unsupported URI scheme"),
    ("meshes/a.glb", "is a .glb file; expected one of STL, OBJ, DAE"),
])
def test_mesh_problems_are_one_error(filename, message, tmp_path):
    urdf = tmp_path / "arm.urdf"
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "a.glb").write_text("x")
    with pytest.raises(ArmtwinError, match=message):
        resolve_mesh(filename, urdf, "link 'l1' collision 1")


def test_meshes_of_every_format_load_with_their_scale(arm4):
    model = load_urdf(arm4)
    got = {}
    for name in ("base", "link2", "link3"):
        geometry = model.link(name).collisions[0]
        assert geometry.kind == "mesh" and geometry.mesh is not None and geometry.mesh.is_absolute()
        mesh = load_mesh(geometry)
        got[geometry.mesh.suffix] = (mesh.bounds, geometry)
    assert np.allclose(got[".stl"][0], [[-0.06, -0.06, -0.05], [0.06, 0.06, 0.05]], atol=1e-6)
    assert np.allclose(got[".obj"][0], [[0.0, -0.02, -0.02], [0.2, 0.02, 0.02]], atol=1e-6)
    # the DAE box is 0.04 x 0.03 x 0.02, scaled by (0.5, 1, 2) in its own frame
    bounds, dae = got[".dae"]
    assert dae.scale == (0.5, 1.0, 2.0)
    assert np.allclose(bounds, [[-0.01, -0.015, -0.02], [0.01, 0.015, 0.02]], atol=1e-6)
    assert load_mesh(dae).is_volume


def test_a_mirroring_scale_keeps_the_mesh_outward(arm4):
    geometry = load_urdf(arm4).link("base").collisions[0]
    from dataclasses import replace

    mirrored = load_mesh(replace(geometry, scale=(-1.0, 1.0, 1.0)))
    assert mirrored.volume > 0 and np.allclose(mirrored.bounds, load_mesh(geometry).bounds, atol=1e-6)


def test_an_unreadable_mesh_is_one_error(arm4):
    path = arm4.parent.parent / "meshes" / "base.stl"
    path.write_bytes(b"solid nothing\nendsolid nothing\n")
    with pytest.raises(ArmtwinError, match="base.stl holds no triangles|cannot read the mesh"):
        load_mesh(load_urdf(arm4).link("base").collisions[0])


@pytest.mark.parametrize("which", ["arm4", "xarm", "kuka", "panda"])
def test_absolute_mesh_paths_change_nothing_else(which, tmp_path):
    path = arm4_urdf(tmp_path) if which == "arm4" else external_urdf(which)
    original = path.read_text()
    text = urdf_with_absolute_meshes(path)
    pattern = re.compile(r'(<mesh\s+filename=")([^"]*)(")')
    new_names = pattern.findall(text)
    assert len(new_names) == len(pattern.findall(original)) > 0
    assert all(Path(name).is_absolute() and Path(name).is_file() for _, name, _ in new_names)
    # putting the original filenames back gives the original byte for byte
    olds = iter(m.group(2) for m in pattern.finditer(original))
    assert pattern.sub(lambda m: m.group(1) + next(olds) + m.group(3), text) == original
    # the copy loads from any folder and gives the same model
    copy = tmp_path / "elsewhere" / "copy.urdf"
    copy.parent.mkdir()
    copy.write_text(text)
    tip = "panda_hand" if which == "panda" else None
    a, b = load_urdf(path, tip=tip), load_urdf(copy, tip=tip)
    assert a.link_names == b.link_names and np.array_equal(a.fk(np.zeros(a.nq)), b.fk(np.zeros(b.nq)))
