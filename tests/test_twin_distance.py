"""The numpy distance bounds (armtwin.twin.distance) bracket what PyBullet measures, and the
kinematic model they ride on (armtwin.twin.geometry.ArmModel) is PyBullet's."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.errors import ArmtwinError
from armtwin.twin import parse_scene
from armtwin.twin.clearance import Clearance
from armtwin.twin.distance import ABOVE, BELOW, bounds, in_frame_of, signed_distance, solids
from armtwin.twin.geometry import COLLISION_MARGIN, ArmModel, check_margins, scene_bodies
from armtwin.urdf import load_robot


def _scene(rng, reach):
    lines = ['name = "solids"']
    for k in range(3):
        r, phi, z = rng.uniform(0.3, 0.9) * reach, rng.uniform(-np.pi, np.pi), rng.uniform(-0.3, 0.6) * reach
        pos = [float(r * np.cos(phi)), float(r * np.sin(phi)), float(z)]
        rpy = rng.uniform(-1.0, 1.0, 3).tolist()
        shape = ("box", "cylinder", "sphere")[k]
        lines += ["[[obstacle]]", f'name = "{shape}"', f'shape = "{shape}"', f"position = {pos}", f"rpy = {rpy}"]
        if shape == "box":
            lines.append(f"size = {rng.uniform(0.02, 0.1, 3).tolist()}")
        elif shape == "cylinder":
            lines += [f"radius = {rng.uniform(0.01, 0.04)}", f"length = {rng.uniform(0.03, 0.15)}"]
        else:
            lines.append(f"radius = {rng.uniform(0.02, 0.05)}")
    return parse_scene("\n".join(lines))


@pytest.mark.parametrize("robot,held", [("hebi-rrr", None), ("makeblock-rrp", None), ("hebi-rrr", 0.03)])
def test_bounds_bracket_pybullet(make_twin, robot, held):
    """For every scene body and random joint states: the arm's lower bound never exceeds the
    twin's clearance to that body, the twin's clearance never exceeds the upper bound by
    BELOW, and the bounds decide most states near the body (they are not vacuous)."""
    rng = np.random.default_rng(7)
    ps = load_robot(robot)
    reach = float(np.linalg.norm(ps.tcp(ps.home)))
    decided = near = 0
    for _ in range(4):
        twin = make_twin(ps, _scene(rng, reach))
        twin.set_held(held)
        model = ArmModel(twin)
        bodies = scene_bodies(twin)
        check_margins(twin, model, bodies)
        Q = rng.uniform(ps.lower, ps.upper, (400, 3))
        pos, rot = model.solid_poses(Q)
        clear = Clearance(twin, self_pairs=False, ground=False)
        for body in bodies:
            assert body.solid is not None
            lo, up = np.full(len(Q), body.base_distance), np.full(len(Q), body.base_distance)
            hlo, hup = np.full(len(Q), np.inf), np.full(len(Q), np.inf)
            for k, kind in enumerate(model.kinds):
                A = solids(kind, pos[:, k], rot[:, k], model.solid_half[k], COLLISION_MARGIN)
                a, b = bounds(*in_frame_of(A, body.solid))
                if model.held and k == len(model.kinds) - 1:
                    hlo, hup = a, b
                else:
                    lo, up = np.minimum(lo, a), np.minimum(up, b)
            dmax = 0.05
            only = np.full((len(Q), len(clear.queries)), np.inf)
            for col, name in enumerate(clear.names):
                if name in (body.name, "held:" + body.name):
                    only[:, col] = -np.inf
            got = clear(Q, dmax, lower=only)
            lo_all, up_all = np.minimum(lo, hlo), np.minimum(up, hup)
            sel = lo_all < dmax
            assert np.all(lo_all[sel] <= got[sel] + ABOVE), (body.name, float((lo_all - got)[sel].max()))
            sel = up_all < dmax - BELOW
            assert np.all(got[sel] <= up_all[sel] + BELOW), (body.name, float((got - up_all)[sel].max()))
            close = got < dmax
            near += int(close.sum())
            decided += int(np.sum(close & ((lo_all >= got - 1e-4) & (up_all <= got + 1e-4))))
    assert near > 50 and decided >= 0.8 * near, (decided, near)


def test_sphere_pairs_are_exact():
    rng = np.random.default_rng(3)
    c = rng.uniform(-0.2, 0.2, (50, 3))
    A = solids("sphere", c, np.eye(3), (0.03, 0.03, 0.03))
    B = solids("box", np.zeros(3), np.eye(3), (0.05, 0.04, 0.1), COLLISION_MARGIN)
    lo, up = bounds(A, B)
    want = signed_distance(B.core(), c) - 0.03 - COLLISION_MARGIN
    np.testing.assert_allclose(lo, want)
    np.testing.assert_allclose(up, want)
    assert ABOVE < BELOW


def test_kinematic_model_is_pybullets(make_twin):
    for robot in ("hebi-rrr", "makeblock-rrp"):
        ps = load_robot(robot)
        twin = make_twin(ps)
        model = ArmModel(twin)
        Q = np.random.default_rng(1).uniform(ps.lower, ps.upper, (40, 3))
        model.check(twin, Q)          # raises on a mismatch beyond 1e-6 m
        tcp = model.place(Q, model.ball_pos[-1:], model.ball_joint[-1:])  # a ball on the last link moves with it
        assert tcp.shape == (40, 1, 3)


def test_a_wrong_collision_margin_is_caught(make_twin, monkeypatch):
    import armtwin.twin.geometry as geometry

    twin = make_twin(load_robot("hebi-rrr"), "default")
    model = ArmModel(twin)
    bodies = scene_bodies(twin)
    check_margins(twin, model, bodies)
    monkeypatch.setattr(geometry, "COLLISION_MARGIN", 2e-3)
    with pytest.raises(ArmtwinError, match="collision margin"):
        check_margins(twin, model, bodies)
