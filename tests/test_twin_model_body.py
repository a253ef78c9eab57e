"""Any robot model in PyBullet: the numpy FK of every link equals PyBullet's to float32, for the
built-in families, a 4-joint URDF arm with meshes (STL, OBJ, DAE) and the pybullet_data arms;
PyBullet reads the meshes with the same scale and size as the model."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.twin.model_body import ModelBody
from armtwin.urdf import load_mesh, load_robot, load_urdf

from _arms import EXTERNAL, arm4_urdf, external_urdf, random_q

#: float32 through a chain of up to 9 transforms, positions of order 1 m
FLOAT32_TOL = 2e-6


@pytest.fixture
def body(bullet_client):
    made = []

    def factory(model, **kw):
        b = ModelBody(model, bullet_client, **kw)
        made.append(b)
        return b

    yield factory
    for b in made:
        b.remove()


@pytest.mark.parametrize("name", ["hebi-rrr", "makeblock-rrp"])
def test_family_frames_equal_pybullet(name, body):
    ps = load_robot(name)
    model = ps.model()
    Q = random_q(model, 20, 11)
    got = body(model, params=ps).link_frames(Q)
    assert np.abs(got - model.frames(Q)).max() < FLOAT32_TOL


@pytest.mark.parametrize("name", ["arm4", *EXTERNAL])
def test_urdf_frames_equal_pybullet(name, body, tmp_path):
    if name == "arm4":
        model = load_urdf(arm4_urdf(tmp_path, finger=True), tip="tool")   # a finger held off the chain
    else:
        model = load_urdf(external_urdf(name), tip=EXTERNAL[name][1])
    Q = random_q(model, 15, 12)
    got = body(model).link_frames(Q)
    assert got.shape == (15, len(model.link_names), 4, 4)
    assert np.abs(got - model.frames(Q)).max() < FLOAT32_TOL


def test_pybullet_reads_the_meshes_as_the_model_does(body, tmp_path):
    model = load_urdf(arm4_urdf(tmp_path))
    b = body(model)
    q = np.array([0.4, -0.3, 0.05, 1.0])
    frames = dict(zip(model.link_names, model.frames(q)))
    for link in ("base", "link2", "link3"):                 # STL, OBJ and the scaled, rotated DAE
        geometry = model.link(link).collisions[0]
        mesh = load_mesh(geometry)
        mesh.apply_transform(frames[link] @ geometry.origin)
        ours = mesh.bounds
        theirs = b.link_aabb(q, link)
        # PyBullet inflates its box by the collision margin, the same on both sides of each axis
        grow_lo, grow_hi = ours[0] - theirs[0], theirs[1] - ours[1]
        assert np.all(grow_lo > 0) and np.all(grow_lo < 6e-3), (link, grow_lo)
        assert np.abs(grow_hi - grow_lo).max() < 1e-5, link
