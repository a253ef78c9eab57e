"""The motion proof's geometry: what the swept test proves clear stays clear over the whole
motion (numpy against exact distances; PyBullet against the twin), and thin walls are neither
refused nor tunnelled."""

from __future__ import annotations

import numpy as np
import pytest

from armtwin.twin.distance import axis_gap, hull_clear, in_frame_of, signed_distance, solids
from armtwin.urdf import load_robot


def _rotation(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def test_a_turning_solid_the_swept_test_proves_clear_never_touches_a_ball():
    """Pure math: a box or cylinder (rounded by a margin) turns by up to 0.3 rad about a random
    axis near a ball. Where the hull of its two end poses, less the sagitta, is proven clear of
    the ball — or a plane across the turn axis separates them — the exact distance stays positive
    at 241 poses along the turn; and the test proves most turns that pass the ball with room."""
    rng = np.random.default_rng(11)
    proven = roomy = roomy_proven = 0
    phis = np.linspace(0.0, 1.0, 241)
    for _ in range(400):
        kind = str(rng.choice(["box", "cylinder", "sphere"]))
        half = rng.uniform(0.004, 0.06, 3)
        if kind == "cylinder":
            half[1] = half[0]
        if kind == "sphere":                   # the held object
            half[:] = half[0]
        margin = 0.0 if kind == "sphere" else 1e-3
        R0 = _rotation(rng.normal(size=3), rng.uniform(0, np.pi))
        c0 = rng.uniform(-0.1, 0.1, 3)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        pivot = c0 + rng.uniform(-0.2, 0.2, 3)
        theta = rng.uniform(0.002, 0.3)
        radius = rng.uniform(0.005, 0.04)
        # the ball near the middle pose, at a random clearance
        Rm = _rotation(axis, theta / 2)
        cm = pivot + Rm @ (c0 - pivot)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        ball_c = cm + direction * (np.linalg.norm(half) + radius + rng.uniform(-0.02, 0.02))
        B = solids("sphere", ball_c, np.eye(3), np.full(3, radius))
        poses = [_rotation(axis, theta * f) for f in phis]
        centres = np.array([pivot + Rf @ (c0 - pivot) for Rf in poses])
        A = solids(kind, centres, np.array([Rf @ R0 for Rf in poses]), half, margin)
        exact = signed_distance(A.core(), np.broadcast_to(ball_c, centres.shape)) - margin - radius
        # the sagitta: the solid's farthest point from the axis, times 1 - cos(theta / 2)
        v = c0 - pivot
        rho = np.linalg.norm(v - (v @ axis) * axis) + (half[0] if kind == "sphere" else np.linalg.norm(half))
        sag = rho * (1.0 - np.cos(theta / 2))
        A0, A1 = A.take([0]), A.take([len(phis) - 1])
        a0, b = in_frame_of(A0, B)
        a1, _ = in_frame_of(A1, B)
        ok = bool(hull_clear(a0, a1, b, np.array([sag + 2e-6]))[0])
        ok_axis = bool(axis_gap(A0, B, axis[None])[0] > 2e-6)
        if ok or ok_axis:
            proven += 1
            assert exact.min() > 0, (kind, half, theta, exact.min())
        if exact.min() > 2 * sag + 2e-3:
            roomy += 1
            roomy_proven += ok or ok_axis
    assert proven > 100 and roomy_proven >= 0.9 * roomy


def test_a_sliding_solid_is_proven_clear_along_a_face():
    """Pure math: a box sliding parallel to a wall 0.1 mm away (a prismatic move: no sagitta) is
    proven clear however far it slides, where sampling would need samples 0.2 mm apart."""
    wall = solids("box", np.zeros(3), np.eye(3), (0.05, 0.002, 0.05), 1e-3)
    gap = 1e-4
    A0 = solids("box", np.array([-0.03, 0.002 + 0.01 + gap, 0.0]), np.eye(3), (0.01, 0.01, 0.01), 1e-3)
    A1 = solids("box", np.array([0.03, 0.002 + 0.01 + gap, 0.0]), np.eye(3), (0.01, 0.01, 0.01), 1e-3)
    a0, b = in_frame_of(A0, wall)
    a1, _ = in_frame_of(A1, wall)
    assert hull_clear(a0, a1, b, np.array([2e-6]))[0]
    assert not hull_clear(a0, a1, b, np.array([gap + 1e-6]))[0]      # and not by more than the gap


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_the_swept_test_is_the_twins(robot, make_twin):
    """PyBullet: random moves of every joint, ending near the default scene's obstacles or the
    ground; where the swept test proves a move clear, the twin's clearance is positive at 101
    states along it; and it proves many of them."""
    from armtwin.rl.bounded import BoundedClearance
    from armtwin.rl import Grid
    from armtwin.twin.clearance import Clearance
    from armtwin.twin.geometry import ArmModel

    ps = load_robot(robot)
    twin = make_twin(ps, "default")
    model = ArmModel(twin)
    bc = BoundedClearance(twin, model)
    clear = Clearance(twin)
    rng = np.random.default_rng(4)
    step = Grid.for_robot(ps, 24).step_size
    t = np.linspace(0.0, 1.0, 101)[:, None]
    proven = 0
    for j in range(3):
        Q = rng.uniform(ps.lower, ps.upper - step, (1500, 3))
        c = bc(Q, 0.01)
        Qa = Q[(c > 0) & (c < 0.01)][:60]
        Qb = Qa.copy()
        Qb[:, j] += step[j] * rng.uniform(0.05, 1.0, len(Qa))
        ok = bc.pairs.swept(Qa, Qb, j)
        for qa, qb in zip(Qa[ok], Qb[ok]):
            assert clear(qa + t * (qb - qa), 0.01).min() > 0
        proven += int(ok.sum())
    assert proven >= 60


@pytest.mark.parametrize("thickness", [1e-3, 2e-4])
def test_a_thin_wall_is_modelled_and_not_tunnelled(make_twin, thickness):
    """A wall of 1 mm or 0.2 mm between two coarse grid states: the twin keeps it a box (its margin
    shrinks with it), the bounds model it exactly, and the motion through it is refused."""
    from armtwin.rl import Grid, build_table
    from armtwin.twin import parse_scene
    from armtwin.twin.geometry import ArmModel, check_margins, scene_bodies

    ps = load_robot("hebi-rrr")
    scene = parse_scene('name = "wall"\n[[obstacle]]\nname = "wall"\nshape = "box"\n'
                        f'size = [0.3, {thickness}, 0.3]\nposition = [0.3, 0.0, 0.1]\n')
    twin = make_twin(ps, scene)
    bodies = scene_bodies(twin)
    assert bodies[0].exact and bodies[0].solid is not None and bodies[0].solid.margin < 1e-3
    check_margins(twin, ArmModel(twin), bodies)
    grid = Grid(np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.2, 0.2]), (3, 2, 2))
    table = build_table(twin, grid, cache_dir=False, workers=1)
    s_left, s_right, mid = grid.encode([0, 0, 0]), grid.encode([2, 0, 0]), grid.encode([1, 0, 0])
    assert not table.collides[s_left] and not table.collides[s_right]
    assert table.collides[mid] or table.motion_collides[s_left, 1] or table.motion_collides[mid, 1]
    col, _ = twin.check_batch(grid.q(np.arange(grid.n_states)))
    np.testing.assert_array_equal(table.collides, col)
