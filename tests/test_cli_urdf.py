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
