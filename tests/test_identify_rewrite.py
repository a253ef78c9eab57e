"""URDF rewriting: PyBullet FK of the rewritten URDF equals the symbolic FK, check_urdf passes,
everything else is preserved, and nothing is overwritten without force."""

import shutil
import subprocess

import numpy as np
import pytest

from armtwin.cli import main
from armtwin.identify import identify, rewrite_urdf, write_params
from armtwin.errors import ArmtwinError
from armtwin.urdf import load_params

CHECK_URDF = shutil.which("check_urdf")
# a few float32 roundings of metre-scale transforms (float32 eps 6e-8 x 0.5 m, times a few)
FLOAT32_TOL = 2e-7


def _recovered(ps, rng):
    """Identify a perturbed robot from noise-free synthetic data: the recovered lengths."""
    true_p = ps.p + rng.uniform(-0.01, 0.01, size=4)
    q = rng.uniform(ps.lower, ps.upper, size=(8, 3))
    res = identify(ps.family, q, ps.family.fk(q, true_p),
                   zero_x=float(ps.family.fk(np.zeros(3), true_p)[0]))
    assert np.allclose(res.p, true_p, atol=1e-12)
    return res.parameters


@pytest.mark.parametrize("robot", ["hebi-rrr", "makeblock-rrp"])
def test_rewritten_urdf_matches_symbolic_fk_in_pybullet(robot, tmp_path, make_twin, rng):
    ps = load_params(robot)
    lengths = _recovered(ps, rng)
    out = tmp_path / "fit.urdf"
    changes = rewrite_urdf(ps.urdf(), ps.family, lengths, out)
    assert {c[0] for c in changes} and all(c[2] != c[3] for c in changes)
    Q = rng.uniform(ps.lower, ps.upper, size=(50, 3))
    p = np.array([lengths[k] for k in ps.family.param_names])
    # double-precision FK of the rewritten file (yourdfpy): equal to 1e-9 m
    import yourdfpy
    model = yourdfpy.URDF.load(str(out), load_meshes=False)
    for qi in Q[:10]:
        model.update_cfg(dict(zip(ps.family.joint_names, qi)))
        xyz = model.get_transform("tcp", "base_link")[:3, 3]
        assert np.max(np.abs(xyz - ps.family.fk(qi, p))) <= 1e-9
    # PyBullet's FK of the rewritten file: pip PyBullet stores transforms in float32
    # (TCP_x at the zero pose comes back as float32(0.435) - 0.435 = 2.4e-9 m), so equality holds
    # to float32 rounding, FLOAT32_TOL, not to 1e-9 m.
    twin = make_twin(ps, urdf_path=out)
    _, tcp = twin.check_batch(Q)
    assert np.max(np.abs(tcp - ps.family.fk(Q, p))) <= FLOAT32_TOL
    # and the nominal URDF does not (the test can fail)
    nominal = make_twin(ps)
    _, tcp0 = nominal.check_batch(Q)
    assert np.max(np.abs(tcp0 - ps.family.fk(Q, p))) > 1e-4
    if CHECK_URDF is None:
        pytest.fail("check_urdf not installed (apt-get install liburdfdom-tools)")
    run = subprocess.run([CHECK_URDF, str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Successfully Parsed XML" in run.stdout


def test_everything_else_is_preserved(tmp_path):
    import yourdfpy
    ps = load_params("hebi-rrr")
    text = ps.urdf()
    # a user-added link (a camera on link3) and a joint with a rotation
    extra = ('<link name="camera"><visual><geometry><box size="0.01 0.02 0.03"/></geometry>'
             '</visual></link><joint name="camera_joint" type="fixed"><parent link="link3"/>'
             '<child link="camera"/><origin xyz="0.05 0.01 0.02" rpy="0.1 0.2 0.3"/></joint>')
    text = text.replace("</robot>", extra + "</robot>")
    src = tmp_path / "in.urdf"
    src.write_text(text)
    lengths = {"l1": 0.09, "l2": 0.18, "l3": 0.25, "o1": 0.04}
    out = tmp_path / "out.urdf"
    rewrite_urdf(src, ps.family, lengths, out)
    a = yourdfpy.URDF.load(str(src), load_meshes=False, build_scene_graph=False)
    b = yourdfpy.URDF.load(str(out), load_meshes=False, build_scene_graph=False)
    assert set(a.link_map) == set(b.link_map) and set(a.joint_map) == set(b.joint_map)
    assert np.allclose(a.joint_map["camera_joint"].origin, b.joint_map["camera_joint"].origin)
    for name in ("joint1", "joint2", "joint3"):
        ja, jb = a.joint_map[name], b.joint_map[name]
        assert ja.limit.lower == jb.limit.lower and ja.limit.upper == jb.limit.upper
        assert np.allclose(ja.axis, jb.axis)
    assert np.allclose(b.joint_map["joint2"].origin[:3, 3], [0.0, -0.04, 0.09])
    assert np.allclose(b.joint_map["joint3"].origin[:3, 3], [0.18, 0.0, 0.0])
    assert np.allclose(b.joint_map["tcp_joint"].origin[:3, 3], [0.25, 0.0, 0.0])
    assert b.link_map["camera"].visuals[0].geometry.box.size.tolist() == [0.01, 0.02, 0.03]


def test_no_overwrite_without_force_and_bad_urdf(tmp_path):
    ps = load_params("makeblock-rrp")
    src = tmp_path / "robot.urdf"
    src.write_text(ps.urdf())
    before = src.read_text()
    for force in (False, True):     # the input is never overwritten, --force or not
        with pytest.raises(ArmtwinError, match="one of this command's inputs"):
            rewrite_urdf(src, ps.family, {**ps.lengths, "l2": 0.1}, src, force=force)
        assert src.read_text() == before
    out = tmp_path / "out.urdf"
    out.write_text("old")
    with pytest.raises(ArmtwinError, match="exists"):
        rewrite_urdf(src, ps.family, {**ps.lengths, "l2": 0.1}, out)
    rewrite_urdf(src, ps.family, {**ps.lengths, "l2": 0.1}, out, force=True)
    assert out.read_text() != "old"
    broken = tmp_path / "broken.urdf"
    broken.write_text(ps.urdf().replace('name="joint2"', 'name="elbow"'))
    with pytest.raises(ArmtwinError, match="no joint 'joint2'"):
        rewrite_urdf(broken, ps.family, ps.lengths, tmp_path / "x.urdf")
    assert not (tmp_path / "x.urdf").exists()
    toml = tmp_path / "p.toml"
    write_params(ps, {**ps.lengths, "l4": -0.05}, toml)
    assert load_params(str(toml)).lengths["l4"] == -0.05
    with pytest.raises(ArmtwinError, match="exists"):
        write_params(ps, ps.lengths, toml)


def test_identify_cli_write_urdf_prints_diff(tmp_path, capsys):
    csv = tmp_path / "m.csv"
    csv.write_text("q1,q2,q3,x,y,z\n1.06,0.59,-0.88,0.229,0.324,0.109\n"
                   "-0.68,1.02,-1.52,0.222,-0.234,0.11\n1.26,0.29,-0.4,0.17,0.393,0.107\n")
    out = tmp_path / "fit.urdf"
    assert main(["identify", "hebi-rrr", str(csv), "--zero-x", "0.435", "--method",
                 "per-point", "--write-urdf", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"wrote URDF {out}" in text and "o1: 0.042500 -> 0.041801 m" in text
    assert 'name="joint2"' in out.read_text()
