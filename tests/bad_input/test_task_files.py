"""Class 5 (task files): ``pick-place -o task.npz`` pins the scene as a policy file does (mesh
files by absolute path and checksum, the scene's hash), so ``execute task.npz`` drives the arm in
the scene it was planned in, from any folder, or refuses; an edited task file is one error line.

Task files once held the scene's TOML text: its mesh paths resolved against the folder
``execute`` ran in (another mesh of the same name there became the obstacle), and a task planned
with ``--scene none`` ran in the default scene. Both robots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.rl.envs.defaults import FAMILY_DEFAULTS
from _npz import edited_npz

TET = "v {x} {y} {z}\nv {x2} {y} {z}\nv {x} {y2} {z}\nv {x} {y} {z2}\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n"
#: a small tetrahedron behind each arm, away from its task
FAR = {"hebi-rrr": (-0.45, 0.45, 0.3), "makeblock-rrp": (-0.2, -0.2, 0.1)}
FAMILY = {"hebi-rrr": "rrr", "makeblock-rrp": "rrp"}


def _tet(corner, size):
    x, y, z = corner
    return TET.format(x=x, y=y, z=z, x2=x + size, y2=y + size, z2=z + size)


@pytest.fixture(scope="module", params=sorted(FAR))
def planned(request, tmp_path_factory):
    """A task planned in a scene with a mesh obstacle (folder ``plan``), and one planned with
    ``--scene none``."""
    from armtwin.cli import main

    robot = request.param
    d = tmp_path_factory.mktemp("task")
    (d / "plan").mkdir()
    (d / "plan" / "tet.obj").write_text(_tet(FAR[robot], 0.03))
    (d / "plan" / "scene.toml").write_text('name = "meshy"\n[[obstacle]]\nname = "tet"\nshape = "mesh"\n'
                                           'file = "tet.obj"\nposition = [0.0, 0.0, 0.0]\n')
    task = FAMILY_DEFAULTS[FAMILY[robot]]
    points = ["--pick", *map(str, task["pick"]), "--place", *map(str, task["place"]), "--bins", "12", "--no-cache"]
    assert main(["pick-place", robot, "--scene", str(d / "plan" / "scene.toml"), *points,
                 "-o", str(d / "mesh.npz")]) == 0
    assert main(["pick-place", robot, "--scene", "none", *points, "-o", str(d / "none.npz")]) == 0
    return robot, d


def test_execute_uses_the_planned_scene_from_any_folder(planned, cli, tmp_path, monkeypatch):
    robot, d = planned
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tet.obj").write_text(_tet((-1.0, -1.0, -1.0), 2.5))     # would swallow the arm
    cli("execute", d / "mesh.npz", "--backend", "sim", "--fast", status=0)
    cli("execute", d / "none.npz", "--backend", "sim", "--fast", status=0)   # not the default scene


def test_a_changed_or_missing_mesh_is_refused(planned, cli, tmp_path):
    robot, d = planned
    mesh = d / "plan" / "tet.obj"
    original = mesh.read_text()
    try:
        mesh.write_text(_tet(FAR[robot], 0.01))
        _, err = cli("execute", d / "mesh.npz", "--backend", "sim", "--fast")
        assert "changed since the task was planned" in err and "plan it again" in err
        mesh.unlink()
        _, err = cli("execute", d / "mesh.npz", "--backend", "sim", "--fast")
        assert "the task's scene needs mesh file" in err and str(mesh) in err
    finally:
        mesh.write_text(original)


def _edited(d, tmp_path, name, **changes):
    return edited_npz(d / "mesh.npz", tmp_path / name, **changes)


def test_an_edited_task_file_is_one_error(planned, cli, tmp_path):
    robot, d = planned
    with np.load(d / "mesh.npz") as z:
        scene, n = json.loads(str(z["scene"])), len(z["path_q"])
    emptied = dict(scene, obstacles=[])
    toml = '[[obstacle]]\nshape = "mesh"\nfile = "tet.obj"\nposition = [0.0, 0.0, 0.0]\n'
    cases = {
        "obstacle removed": (dict(scene=np.array(json.dumps(emptied))), "does not match its stored scene hash"),
        "scene not JSON": (dict(scene=np.array("{")), "the task file's scene is damaged"),
        "no scene hash": (dict(scene_hash=None), "the task file's scene is damaged"),
        "unknown format": (dict(format=np.array("armtwin-task-9")), "task file format 'armtwin-task-9'"),
        "older, with a mesh": (dict(format=np.array("armtwin-task-1"), scene=None, scene_hash=None,
                                    scene_toml=np.array(toml)), "plan it again"),
        "gripper past the path": (dict(gripper_index=np.array([3, n + 5])), "gripper events must pair"),
        "held radius NaN": (dict(held_radius=np.array(np.nan)), "held_radius must be > 0 m"),
        "a NaN joint": (dict(path_q=np.where(np.arange(3 * n).reshape(n, 3) == 4, np.nan, 0.0)), "finite"),
    }
    for name, (changes, needle) in cases.items():
        _, err = cli("execute", _edited(d, tmp_path, name.replace(" ", "_") + ".npz", **changes), "--backend", "sim",
                     "--fast")
        assert needle in err, (name, err)
