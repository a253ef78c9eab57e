"""Bring your own arm, on the command line: every ROBOT argument takes a URDF path with
--base/--tip. The done-means of issue 20 as CLI tests, on a URDF from outside this project
(pybullet_data's KUKA iiwa, 7 R with STL meshes) and on the 4-joint test arm (tests/_arms.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.urdf import load_robot

from _arms import arm4_urdf, external_urdf

KUKA = str(external_urdf("kuka"))


@pytest.fixture(scope="module")
def arm4(tmp_path_factory):
    return str(arm4_urdf(tmp_path_factory.mktemp("arm4"), finger=True))


def _args(name, arm4):
    return [KUKA] if name == "kuka" else [arm4, "--tip", "tool"]


@pytest.mark.parametrize("name", ["kuka", "arm4"])
def test_check_fk_render(name, arm4, capsys, tmp_path):
    robot = _args(name, arm4)
    model = load_robot(robot[0], tip=robot[2] if len(robot) > 1 else None).model()
    q = np.linspace(-0.3, 0.4, model.nq).clip(model.lower, model.upper)
    assert main(["fk", *robot, *map(str, q), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["joint_names"] == list(model.joint_names)
    assert np.allclose(out["tcp_model_m"], model.tcp(q), atol=1e-12)
    assert np.allclose(out["tcp_twin_m"], model.tcp(q), atol=5e-7)
    assert "tcp_symbolic_m" not in out
    assert main(["check", *robot, "--samples", "200"]) == 0
    text = capsys.readouterr().out
    assert "check passed" in text and f"{model.nq} joints" in text
    png = tmp_path / "arm.png"
    assert main(["render", *robot, "-o", str(png), "--size", "80x60", "--q", *map(str, q)]) == 0
    assert png.stat().st_size > 200


def test_check_lists_the_pairs_an_srdf_would_disable(arm4, capsys):
    assert main(["check", arm4, "--tip", "tool", "--samples", "100"]) == 0
    out = capsys.readouterr()
    assert '<disable_collisions link1="finger" link2="link4" reason="Always"/>' in out.out
    assert "finger_joint" in out.err and "held at 0.005 m" in out.err        # the held joint is said


@pytest.mark.parametrize("argv,fragment", [
    (["fk", KUKA, "0", "0"], "Q must be 7 numbers (lbr_iiwa_joint_1"),
    (["fk", KUKA, "--tip", "nowhere", "0"], "nowhere"),
    (["fk", "hebi-rrr", "--tip", "tcp", "0", "0", "0"], "--base/--tip choose the chain of a URDF"),
    (["render", KUKA, "-o", "x.png", "--q", "9", "0", "0", "0", "0", "0", "0"], "lbr_iiwa_joint_1 = 9"),
    (["fk", KUKA, "--set", "l3=0.2", *["0"] * 7], "unknown parameter for a URDF robot"),
])
def test_urdf_robot_errors_are_one_line(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("armtwin: error: ") and fragment in err[0], err


def _real_arm(model, src, out, mm=3.0, seed=1):
    """A 'real' arm: the URDF at ``src`` with every chain origin translation off by up to ``mm``."""
    from armtwin.identify import rewrite_chain_urdf

    rng = np.random.default_rng(seed)
    real = {k: model.parameter(k) + rng.uniform(-mm, mm) * 1e-3 for k in model.parameter_names(offsets=False)}
    rewrite_chain_urdf(src, real, out)
    return out


@pytest.fixture(scope="module", params=["kuka", "arm4"])
def calibrated(request, tmp_path_factory, arm4):
    """suggest-poses -> measure (sim, the real arm as another URDF) -> identify --write-urdf, on the
    command line: (robot argv, model, real URDF, corrected URDF, folder)."""
    from _arms import linked_copy

    folder = tmp_path_factory.mktemp(request.param)
    if request.param == "kuka":
        src = linked_copy("kuka", folder)
        argv = [str(src)]
    else:
        src = arm4_urdf(folder, finger=True)
        argv = [str(src), "--tip", "tool"]
    model = load_robot(src, tip=argv[2] if len(argv) > 1 else None).model()
    real = _real_arm(model, src, src.parent / "real.urdf")
    poses, meas, fixed = folder / "poses.csv", folder / "meas.csv", src.parent / "fixed.urdf"
    assert main(["suggest-poses", *argv, "-n", "30", "-o", str(poses)]) == 0
    assert main(["measure", *argv, "--backend", "sim", "--fast", "--true-urdf", str(real), "--tcp-noise", "0.0001",
                 "--seed", "3", "--poses", str(poses), "-o", str(meas)]) == 0
    assert main(["identify", *argv, str(meas), "--method", "nonlinear", "--write-urdf", str(fixed)]) == 0
    return argv, model, real, fixed, folder


def test_suggest_measure_identify_write_urdf(calibrated, capsys):
    argv, model, real, fixed, folder = calibrated
    header = (folder / "poses.csv").read_text().splitlines()[0]
    assert header == ",".join(model.joint_names)
    rows = (folder / "meas.csv").read_text().splitlines()
    assert rows[0] == ",".join([*model.joint_names, "x", "y", "z", "t"]) and len(rows) == 31
    chain = dict(base=model.base, tip=model.tip)
    corrected, truth = load_robot(fixed, **chain).model(), load_robot(real, **chain).model()
    Q = np.random.default_rng(9).uniform(model.lower, model.upper, size=(2000, model.nq))
    worst = lambda m: float(np.linalg.norm(m.tcp(Q) - truth.tcp(Q), axis=1).max())    # noqa: E731
    assert worst(model) > 2e-3                                  # the real arm is off by millimetres
    assert worst(corrected) < 0.5e-3                            # identified to within half a millimetre
    import subprocess

    assert subprocess.run(["check_urdf", str(fixed)], capture_output=True).returncode == 0
    capsys.readouterr()
    assert main(["identify", *argv, str(folder / "meas.csv"), "--method", "lstsq", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "lstsq" and out["condition_number"] > 1 and out["identifiability"]["held"]
    assert set(out["std"]) == set(out["parameters"]) and all(v > 0 for v in out["std"].values())


def test_mirror_a_urdf_arm_on_the_sim_backend(arm4, tmp_path, capsys):
    for argv in ([KUKA], [arm4, "--tip", "tool"]):
        log = tmp_path / "mirror.csv"
        assert main(["mirror", *argv, "--backend", "sim", "--fast", "--duration", "2", "--quiet", "--log", str(log),
                     "--force"]) == 0
        model = load_robot(argv[0], tip=argv[2] if len(argv) > 1 else None).model()
        rows = log.read_text().splitlines()
        assert rows[0].split(",")[:model.nq + 3] == [*model.joint_names, "x", "y", "z"] and len(rows) > 150
        Q = np.array([[float(v) for v in r.split(",")[:model.nq]] for r in rows[1:]])
        assert np.ptp(Q, axis=0).max() > 0.05                     # the scripted sweep moves the arm
        tcp = np.array([[float(v) for v in r.split(",")[model.nq:model.nq + 3]] for r in rows[1:]])
        assert np.abs(tcp - model.tcp(Q)).max() < 1e-5


def test_a_table_fill_of_a_sub_chain_train_run_and_execute(tmp_path, capsys):
    from armtwin.rl import Grid

    sub = load_robot(KUKA, tip="lbr_iiwa_link_3")
    grid = Grid.for_robot(sub, 5)
    goal = sub.tcp(grid.q(grid.nearest([1.4, 1.0, 0.0])))
    policy = tmp_path / "kuka3.npz"
    assert main(["train", KUKA, "--tip", "lbr_iiwa_link_3", "--goal", *map(str, goal), "--bins", "5",
                 "--no-cache", "-o", str(policy), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["states"] == 125 and out["goal_states"] >= 1
    assert main(["run", str(policy), "--start", "0", "0", "0", "--json"]) == 0
    run = json.loads(capsys.readouterr().out)
    assert run["reached"] and np.linalg.norm(np.asarray(run["final_tcp"]) - goal) < 0.03
    assert main(["execute", str(policy), "--backend", "sim", "--fast", "--seed", "1"]) == 0
    assert "distance to goal" in capsys.readouterr().out


def test_a_small_grid_of_the_four_joint_arm(arm4, tmp_path, capsys):
    from armtwin.rl import Grid

    robot = load_robot(arm4, tip="tool")
    grid = Grid.for_robot(robot, 3)
    goal = robot.tcp(grid.q(grid.nearest([0.0, 0.0, 0.05, 0.0])))
    policy = tmp_path / "arm4.npz"
    assert main(["train", arm4, "--tip", "tool", "--goal", *map(str, goal), "--bins", "3", "--no-cache",
                 "-o", str(policy), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["states"] == 81 and 0 < out["colliding_states"] < 81
    assert main(["run", str(policy), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["reached"]
