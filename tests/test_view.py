"""The live view (armtwin.view) through viser's server-side API; no browser here.

The browser test is tests/test_view_browser.py.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armtwin.twin import load_scene
from armtwin.view import TwinView, is_loopback
from armtwin.view.controls import JointControls
from armtwin.errors import ArmtwinError
from armtwin.urdf import load_robot

RRR = load_robot("hebi-rrr")
RRP = load_robot("makeblock-rrp")
# the arm bent down through the table (z = 0) of the default scene
RRR_INTO_TABLE = np.array([0.0, -0.5, -1.5])


@pytest.fixture
def view_of(make_twin):
    """Factory ``view_of(ps, scene)``: a TwinView on the session's PyBullet client, closed after the test."""
    views = []

    def factory(ps, scene=None, **kw):
        scene = load_scene(scene, ps.family.name)
        v = TwinView(ps, scene, twin=make_twin(ps, scene), announce=False, **kw)
        views.append(v)
        return v

    yield factory
    for v in views:
        v.close()


def node(view, name):
    h = view.server.scene.get_handle_by_name(name)
    assert h is not None, f"scene node {name} missing"
    return h


@pytest.mark.parametrize("ps", [RRR, RRP], ids=lambda p: p.name)
def test_scene_holds_robot_obstacles_and_tcp(view_of, ps):
    scene = load_scene("default", ps.family.name)
    assert scene.obstacles, "the default scene should have obstacles"
    view = view_of(ps, "default")
    assert view.url == f"http://127.0.0.1:{view.port}" and view.port > 0
    assert node(view, "/robot/model/visual").visible
    assert not node(view, "/robot/hit/visual").visible
    assert not node(view, "/ghost/visual").visible
    for ob in scene.obstacles:
        h = node(view, f"/obstacles/{ob.name}")
        np.testing.assert_allclose(h.position, ob.position)
    node(view, "/ground")
    frame = view.flush()
    # the TCP marker sits where the twin's TCP is, which the symbolic model predicts
    np.testing.assert_allclose(node(view, "/tcp").position, frame.tcp_twin, atol=1e-6)
    np.testing.assert_allclose(frame.tcp_twin, ps.family.fk(frame.q, ps.p), atol=1e-6)


joint_fracs = st.tuples(*[st.floats(0.0, 1.0) for _ in range(3)])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fracs=joint_fracs)
def test_moving_a_slider_moves_the_twin_as_the_model_says(view_of, fracs):
    ps = RRR
    view = view_of(ps, None)
    controls = JointControls(view)
    target = ps.lower + np.asarray(fracs) * (ps.upper - ps.lower)
    for slider, value in zip(controls.sliders, target):
        slider.value = float(value)  # what a browser's slider drag does, server side
    frame = view.flush()
    np.testing.assert_allclose(frame.q, target)
    np.testing.assert_allclose(controls.q, target)
    np.testing.assert_allclose(frame.tcp_twin, ps.family.fk(target, ps.p), atol=1e-6)
    np.testing.assert_allclose(node(view, "/tcp").position, frame.tcp_twin, atol=1e-6)
    assert "TCP twin" in view._readout_md.content


def test_one_slider_changes_only_its_joint(view_of):
    ps = RRP
    view = view_of(ps, None)
    controls = JointControls(view, q0=[0.2, -0.3, -0.02])
    before = view.flush()
    controls.sliders[2].value = -0.05  # the prismatic axis: only z moves, by the same amount
    after = view.flush()
    np.testing.assert_allclose(after.q, [0.2, -0.3, -0.05])
    np.testing.assert_allclose(after.tcp_twin - before.tcp_twin, [0.0, 0.0, -0.03], atol=1e-6)


def test_collision_turns_the_arm_red_and_names_the_contact(view_of):
    view = view_of(RRR, "default")
    view.set_q(RRR_INTO_TABLE)
    frame = view.flush()
    assert frame.collision and frame.contacts
    assert any("ground" in pair for pair in frame.contacts)
    assert node(view, "/robot/hit/visual").visible and not node(view, "/robot/model/visual").visible
    assert "COLLISION" in view._readout_md.content and "ground" in view._readout_md.content
    view.set_q([0.0, 0.5, -0.5])
    frame = view.flush()
    assert not frame.collision and frame.contacts == ()
    assert node(view, "/robot/model/visual").visible and not node(view, "/robot/hit/visual").visible
    # a caller's verdict (e.g. the bridge's) overrides the view's twin, both ways
    view.set_q([0.0, 0.5, -0.5], collision=True)
    assert view.flush().collision and node(view, "/robot/hit/visual").visible
    view.set_q(RRR_INTO_TABLE, collision=False)
    assert not view.flush().collision and node(view, "/robot/model/visual").visible


def test_latest_value_wins_and_updates_coalesce(view_of):
    view = view_of(RRR, None)
    qs = np.linspace([-1.0, 0.0, -1.0], [1.0, 1.0, 1.0], 2000)
    for q in qs:
        view.set_q(q)
    frame = view.flush()
    np.testing.assert_allclose(frame.q, qs[-1])
    np.testing.assert_allclose(frame.tcp_twin, RRR.family.fk(qs[-1], RRR.p), atol=1e-6)
    assert view.frames_drawn < len(qs)  # the drawing thread skipped stale states


def test_out_of_limit_state_is_reported_not_raised(view_of):
    view = view_of(RRR, None)
    view.set_q([0.0, 0.0, 3.0])  # joint 3 beyond its 2.5 rad limit (e.g. raw feedback)
    frame = view.flush()
    assert frame.tcp_twin is None and "outside" in frame.error
    np.testing.assert_allclose(frame.tcp_model, RRR.family.fk([0.0, 0.0, 3.0], RRR.p))
    assert "outside limits" in view._readout_md.content
    view.set_q([0.0, 0.0, 0.0])
    assert view.flush().error is None


def test_status_ghost_points_and_path(view_of):
    view = view_of(RRR, "default")
    view.set_status("feedback 12 ms · ok")
    view.set_ghost([0.3, 0.4, -0.2])
    view.flush()
    assert "feedback 12 ms" in view._status_md.content
    assert node(view, "/ghost/visual").visible
    view.set_ghost(None)
    view.flush()
    assert not node(view, "/ghost/visual").visible

    view.add_point("pick", [0.3, 0.1, 0.05], 0.015)
    view.add_point("place", [0.1, -0.3, 0.05], 0.0)
    np.testing.assert_allclose(node(view, "/points/pick/marker").position, [0.3, 0.1, 0.05])
    assert node(view, "/points/pick/tolerance").radius == pytest.approx(0.015)
    assert not node(view, "/points/place/tolerance").visible

    pts = RRR.family.fk(np.linspace([0, 0, 0], [0.5, 0.5, -0.5], 7), RRR.p)
    view.show_path(pts)
    segs = node(view, "/path").points
    assert segs.shape == (6, 2, 3)
    np.testing.assert_allclose(segs[:, 0], pts[:-1], atol=1e-6)
    np.testing.assert_allclose(segs[:, 1], pts[1:], atol=1e-6)
    view.show_path(np.empty((0, 3)))
    assert view.server.scene.get_handle_by_name("/path") is None


def test_play_animates_to_the_end(view_of):
    view = view_of(RRR, None)
    path = np.linspace([0.0, 0.0, 0.0], [0.4, 0.8, -0.6], 6)
    view.play(path, dt=0.01)
    frame = view.flush()
    np.testing.assert_allclose(frame.q, path[-1])
    with pytest.raises(ArmtwinError, match="row 1"):
        view.play([[0, 0, 0], [0, 0, 9.0]], dt=0.01)
    with pytest.raises(ArmtwinError, match="dt"):
        view.play(path, dt=0.0)


def test_plan_player_with_a_real_grid_rollout(view_of):
    from armtwin.rl.grid import Grid
    from armtwin.rl.planners import rollout

    ps = RRR
    grid = Grid.for_robot(ps, 5)
    next_state = grid.next_states()
    outcome = np.zeros_like(next_state, dtype=np.int8)
    policy = np.full(grid.n_states, 3, dtype=np.int64)  # always: joint 2 one bin up
    tcp = ps.family.fk(grid.q(np.arange(grid.n_states)), ps.p)

    def planner(q):
        states = rollout(policy, next_state, outcome, grid.nearest(q), 50)
        return grid.q(states), tcp[states]

    view = view_of(ps, None)
    controls = JointControls(view, q0=[0.0, -0.5, 0.0], planner=planner, dt=0.01)
    assert node(view, "/path").points.shape == (4, 2, 3)  # 5 bins of joint 2: 4 moves
    assert controls.play_button is not None  # a planner was given
    controls.play_button.value = True  # a click, server side (callbacks run synchronously)
    frame = view.flush()
    np.testing.assert_allclose(frame.q, [0.0, ps.upper[1], 0.0])
    np.testing.assert_allclose([s.value for s in controls.sliders], [0.0, ps.upper[1], 0.0])
    assert "4 steps" in controls.plan_md.content


def test_bad_input_raises_armtwin_errors(view_of):
    view = view_of(RRR, None)
    for bad in ([0, 0], [0, 0, float("nan")], "abc", [[0, 0, 0]]):
        with pytest.raises(ArmtwinError, match="3 finite numbers"):
            view.set_q(bad)
    with pytest.raises(ArmtwinError, match="tolerance"):
        view.add_point("goal", [0, 0, 0], -0.01)
    with pytest.raises(ArmtwinError, match="name"):
        view.add_point("a/b", [0, 0, 0], 0.01)
    with pytest.raises(ArmtwinError, match="position"):
        view.add_point("goal", [0, 0], 0.01)
    with pytest.raises(ArmtwinError, match=r"\(N, 3\)"):
        view.show_path([[0, 0]])
    with pytest.raises(ArmtwinError, match="port"):
        TwinView(RRR, None, port=70000, announce=False)
    view.close()
    view.close()  # twice is fine
    with pytest.raises(ArmtwinError, match="closed"):
        view.add_point("goal", [0, 0, 0], 0.01)


def test_missing_viser_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "viser", None)
    with pytest.raises(ArmtwinError, match=r"armtwin\[view\]"):
        TwinView(RRR, None)


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20")
    with pytest.raises(ArmtwinError, match="resolve"):
        is_loopback("no-such-host.invalid")


def test_cli_view_runs_for_a_duration(capsys):
    from armtwin.cli import main

    assert main(["view", "hebi-rrr", "--duration", "0.3", "--start", "0.1", "0.5", "-0.4"]) == 0
    out, err = capsys.readouterr()
    assert "http://127.0.0.1:" in err and "warning" not in err
    tcp = RRR.family.fk([0.1, 0.5, -0.4], RRR.p)
    assert f"TCP twin = ({tcp[0]:.4f}, {tcp[1]:.4f}, {tcp[2]:.4f})" in out


def test_cli_view_warns_off_loopback_and_rejects_bad_input(capsys):
    from armtwin.cli import main

    assert main(["view", "hebi-rrr", "--host", "0.0.0.0", "--duration", "0.2", "--scene", "none"]) == 0
    assert "not loopback" in capsys.readouterr().err
    assert main(["view", "hebi-rrr", "--start", "0", "0", "9", "--duration", "0.2"]) == 2
    assert "outside" in capsys.readouterr().err
    assert main(["view", "hebi-rrr", "--port", "99999", "--duration", "0.2"]) == 2
    assert "--port" in capsys.readouterr().err


@pytest.fixture(scope="module")
def reach_policy(tmp_path_factory):
    """A small real policy file for hebi-rrr in its default scene, written by 'armtwin train'."""
    from armtwin.cli import main

    path = tmp_path_factory.mktemp("view") / "reach.npz"
    assert main(["train", "hebi-rrr", "--goal", "0.1", "0.3", "0.25", "--bins", "16", "--tolerance", "0.04",
                 "-o", str(path)]) == 0
    return path


def test_playing_a_policy_brings_the_twin_to_its_goal(view_of, reach_policy):
    from armtwin.cli.view import policy_planner

    ps = RRR
    planner, goal, tolerance, scene = policy_planner(str(reach_policy), ps, None)
    assert scene.hash() == load_scene("default", "rrr").hash()
    view = view_of(ps, scene)
    view.add_point("goal", goal, tolerance)
    controls = JointControls(view, q0=[0.0, 0.0, 0.0], planner=planner, dt=0.005)
    path = node(view, "/path").points
    assert controls.path_q is not None  # planned when the controls were built
    assert len(path) == len(controls.path_q) - 1 >= 1
    assert np.linalg.norm(path[-1, 1] - goal) <= tolerance + 1e-6  # the drawn path ends at the goal
    assert controls.play()
    frame = view.flush()
    assert np.linalg.norm(frame.tcp_twin - goal) <= tolerance + 1e-6
    assert not frame.collision
    assert controls.path_q is not None
    np.testing.assert_allclose(controls.q, controls.path_q[-1])


def test_cli_view_with_a_policy_checks_robot_and_scene(capsys, reach_policy):
    from armtwin.cli import main

    assert main(["view", "hebi-rrr", "--policy", str(reach_policy), "--duration", "0.2"]) == 0
    capsys.readouterr()
    assert main(["view", "makeblock-rrp", "--policy", str(reach_policy), "--duration", "0.2"]) == 2
    assert "trained for robot 'hebi-rrr'" in capsys.readouterr().err
    assert main(["view", "hebi-rrr", "--policy", str(reach_policy), "--scene", "none", "--duration", "0.2"]) == 2
    assert "another scene" in capsys.readouterr().err


def test_overlay_of_another_twin_shows_the_kinematic_error(view_of):
    longer = RRR.with_lengths({"l3": 0.30})
    view = view_of(RRR, None)
    view.add_overlay("twin", longer)
    assert not node(view, "/overlay/twin/visual").visible
    q = np.array([0.3, 0.4, -0.6])
    view.set_overlay("twin", q)
    assert node(view, "/overlay/twin/visual").visible
    # the overlay's tcp link frame sits where the other robot's FK puts its TCP
    tcp_frame = view._overlays["twin"][0]._urdf.get_transform("tcp", "base_link")
    np.testing.assert_allclose(tcp_frame[:3, 3], longer.tcp(q), atol=1e-9)
    view.set_overlay("twin", None)
    assert not node(view, "/overlay/twin/visual").visible
    with pytest.raises(ArmtwinError, match="no overlay named"):
        view.set_overlay("other", q)
    with pytest.raises(ArmtwinError, match="joints"):
        view.add_overlay("scara", _renamed_joints())


def _renamed_joints():
    from dataclasses import replace

    fam = replace(RRR.family, joint_names=("a", "b", "c"))
    return replace(RRR, family=fam)
