"""The rewritten URDF's link shapes follow the identified lengths (the corrected twin collides
exactly like a freshly generated one); shapes the user added stay as they were."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.identify import rewrite_urdf
from armtwin.urdf import load_params

NEW = {"hebi-rrr": {"l2": 0.2, "l3": 0.24}, "makeblock-rrp": {"l2": 0.105, "l3": 0.063, "l4": -0.05}}


@pytest.mark.parametrize("robot", sorted(NEW))
def test_the_rewritten_urdf_collides_like_the_generated_one(robot, tmp_path, make_twin):
    import yourdfpy

    from armtwin.twin import load_scene

    ps = load_params(robot)
    # a user's addition to link2: a second collision shape that must survive untouched
    extra = '<collision><origin xyz="0.01 0 0.03"/><geometry><sphere radius="0.0123"/></geometry></collision>'
    text = ps.urdf().replace('<link name="link2">', '<link name="link2">' + extra, 1)
    src, out = tmp_path / "in.urdf", tmp_path / "out.urdf"
    src.write_text(text)
    lengths = dict(ps.lengths, **NEW[robot])
    changes = rewrite_urdf(src, ps.family, lengths, out, geometry=ps.geometry, name=f"{robot}-corrected")
    assert {c[0] for c in changes if c[1] == "shape"} >= {"link2", "link3"}
    got = yourdfpy.URDF.load(str(out), load_meshes=False, build_scene_graph=False)
    assert got.robot.name == f"{robot}-corrected"
    spheres = [c for c in got.link_map["link2"].collisions if c.geometry.sphere is not None]
    assert len(spheres) == 1 and spheres[0].geometry.sphere.radius == pytest.approx(0.0123)
    # without the user's sphere the rewritten URDF collides exactly like the generated one
    plain = tmp_path / "plain.urdf"
    rewrite_urdf(ps.urdf(), ps.family, lengths, plain, geometry=ps.geometry)
    fixed = ps.with_lengths(lengths)
    scene = load_scene("default", family=ps.family.name)
    rng = np.random.default_rng(7)
    Q = rng.uniform(ps.lower, ps.upper, size=(400, 3))
    generated = make_twin(fixed, scene)
    want = generated.check_batch(Q)[0]
    want_clear = [generated.clearance(q, 0.05) for q in Q[:40]]
    rewritten = make_twin(fixed, scene, urdf_path=plain)
    assert np.array_equal(rewritten.check_batch(Q)[0], want)
    assert np.allclose([rewritten.clearance(q, 0.05) for q in Q[:40]], want_clear, atol=1e-7)
    # the old behaviour (origins only) would not: its links keep the old lengths
    stale = tmp_path / "stale.urdf"
    rewrite_urdf(ps.urdf(), ps.family, lengths, stale)
    old = make_twin(fixed, scene, urdf_path=stale)
    assert not np.allclose([old.clearance(q, 0.05) for q in Q[:40]], want_clear, atol=1e-7)
