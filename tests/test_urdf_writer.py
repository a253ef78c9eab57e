"""URDF writer: determinism, structure, and the ROS parser check_urdf."""

from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest

from armtwin.urdf import load_robot

ROBOTS = ["hebi-rrr", "makeblock-rrp"]


def _find(el: ET.Element, path: str) -> ET.Element:
    found = el.find(path)
    assert found is not None, f"<{el.tag} name={el.get('name')!r}> has no {path}"
    return found


def _num(el: ET.Element, key: str) -> float:
    value = el.get(key)
    assert value is not None, f"<{el.tag}> has no attribute {key!r}"
    return float(value)


@pytest.mark.parametrize("name", ROBOTS)
def test_same_input_gives_byte_identical_text(name):
    assert load_robot(name).urdf() == load_robot(name).urdf()
    assert load_robot(name).urdf_hash() == load_robot(name).urdf_hash()
    assert load_robot(name, ["l2=0.15"]).urdf_hash() != load_robot(name).urdf_hash()


@pytest.mark.parametrize("name", ROBOTS)
def test_structure(name):
    ps = load_robot(name)
    root = ET.fromstring(ps.urdf())
    links = [l.get("name") for l in root.findall("link")]
    assert links == ["base_link", "link1", "link2", "link3", "tcp"]
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert [joints[n].get("type") for n in ("joint1", "joint2", "joint3")] == list(ps.family.joint_types)
    assert joints["tcp_joint"].get("type") == "fixed"
    for link in root.findall("link"):
        assert _num(_find(link, "inertial/mass"), "value") > 0
        inertia = _find(link, "inertial/inertia")
        assert all(_num(inertia, k) > 0 for k in ("ixx", "iyy", "izz"))
        assert _find(link, "collision/geometry")[0].tag in {"box", "cylinder", "sphere"}
    for j, name_ in enumerate(("joint1", "joint2", "joint3")):
        lim = _find(joints[name_], "limit")
        assert _num(lim, "lower") == ps.lower[j] and _num(lim, "upper") == ps.upper[j]


@pytest.mark.parametrize("name", ROBOTS)
def test_check_urdf_accepts_it(name, tmp_path):
    exe = shutil.which("check_urdf")
    assert exe, "check_urdf (Debian package liburdfdom-tools) must be installed"
    path = tmp_path / f"{name}.urdf"
    path.write_text(load_robot(name).urdf())
    out = subprocess.run([exe, str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "Successfully Parsed XML" in out.stdout
    assert "child(1):  tcp" in out.stdout


@pytest.mark.parametrize("name", ROBOTS)
def test_mujoco_keeps_the_tcp_frame_and_a_rewrite_keeps_the_element(name):
    """MuJoCo fuses bodies on fixed joints into their parent unless told not to: the writer emits
    ``<mujoco><compiler fusestatic="false"/></mujoco>`` in ``<robot>``, and the identifier's
    rewrite (yourdfpy, which drops unknown elements) carries it over."""
    from armtwin.identify.rewrite import urdf_with_lengths

    ps = load_robot(name)
    for text in (ps.urdf(), urdf_with_lengths(ps.urdf(), ps.family, dict(ps.lengths), geometry=ps.geometry)[0]):
        root = ET.fromstring(text.encode())
        compilers = root.findall("mujoco/compiler")
        assert len(compilers) == 1 and compilers[0].get("fusestatic") == "false"
        assert root.find("link[@name='tcp']") is not None


# ---------------------------------------------------------------------- a family of four joints
def _four_joint_family(name="rrrr4", origins=None, **kw):
    from armtwin.urdf import Family
    from armtwin.urdf.shapes import box, rod_x, rod_z

    def tcp(t1, t2, t3, t4, h, a, b, c):
        import sympy as sp

        r = a * sp.cos(t2) + b * sp.cos(t2 + t3) + c * sp.cos(t2 + t3 + t4)
        return [r * sp.cos(t1), r * sp.sin(t1), h + a * sp.sin(t2) + b * sp.sin(t2 + t3) + c * sp.sin(t2 + t3 + t4)]

    def default_origins(L):
        return {"joint1": (0.0, 0.0, 0.0), "joint2": (0.0, 0.0, L["h"]), "joint3": (L["a"], 0.0, 0.0),
                "joint4": (L["b"], 0.0, 0.0), "tcp_joint": (L["c"], 0.0, 0.0)}

    def shapes(L, g):
        return {"base_link": rod_z(0.0, 0.05, 0.04), "link1": rod_z(0.05, L["h"] - 0.02, 0.02),
                "link2": rod_x(0.0, L["a"], 0.02), "link3": rod_x(0.0, L["b"], 0.015),
                "link4": rod_x(0.0, L["c"] - 0.02, 0.01), "tcp": box((0.02, 0.02, 0.02), (-0.01, 0.0, 0.0))}

    return Family(name=name, description="four revolute joints", param_names=("h", "a", "b", "c"),
                  joint_types=("revolute",) * 4, joint_axes=((0.0, 0.0, 1.0),) + ((0.0, -1.0, 0.0),) * 3,
                  expr_fn=tcp, origins_fn=origins or default_origins, shapes_fn=shapes,
                  camera_fn=lambda L: {"target": (0, 0, 0), "distance": 1.0, "yaw": 0.0, "pitch": -30.0}, **kw)


FOUR_TOML = """
name = "four-test"
family = "{family}"
[lengths]
h = 0.12
a = 0.2
b = 0.15
c = 0.08
[limits]
lower = [-2.5, -1.5, -2.0, -2.0]
upper = [2.5, 1.5, 2.0, 2.0]
[geometry]
base_radius = 0.04
base_height = 0.05
link_radius = [0.02, 0.015, 0.01]
gripper_size = [0.02, 0.02, 0.02]
"""


@pytest.fixture
def register(tmp_path):
    from armtwin.urdf import FAMILIES, register_family

    names = []

    def factory(family):
        register_family(family, replace=True)
        names.append(family.name)
        path = tmp_path / f"{family.name}.toml"
        path.write_text(FOUR_TOML.format(family=family.name))
        return load_robot(str(path))

    yield factory
    for n in names:
        FAMILIES.pop(n, None)


def test_a_four_joint_family_writes_all_four_joints(register, tmp_path):
    import numpy as np

    ps = register(_four_joint_family())
    assert ps.family.joint_names == ("joint1", "joint2", "joint3", "joint4")
    root = ET.fromstring(ps.urdf())
    joints = [j.get("name") for j in root.findall("joint")]
    assert joints == ["joint1", "joint2", "joint3", "joint4", "tcp_joint"]
    assert [l.get("name") for l in root.findall("link")] == ["base_link", "link1", "link2", "link3", "link4", "tcp"]
    lim = _find(root.find("joint[@name='joint4']"), "limit")       # type: ignore[arg-type]
    assert _num(lim, "lower") == -2.0 and _num(lim, "upper") == 2.0
    path = tmp_path / "four.urdf"
    path.write_text(ps.urdf())
    exe = shutil.which("check_urdf")
    assert exe, "check_urdf (Debian package liburdfdom-tools) must be installed"
    assert subprocess.run([exe, str(path)], capture_output=True).returncode == 0
    # the written URDF is the family: its model's FK equals the sympy model's
    from armtwin.urdf import load_urdf

    Q = np.random.default_rng(0).uniform(ps.lower, ps.upper, size=(50, 4))
    assert np.abs(load_urdf(path).tcp(Q) - ps.tcp(Q)).max() < 1e-12
    assert np.abs(ps.model().tcp(Q) - ps.tcp(Q)).max() < 1e-12


def test_a_family_whose_joints_the_writer_cannot_write_is_an_error(register):
    from armtwin.errors import ArmtwinError

    def three_origins(L):            # written for three joints: joint4 has no origin
        return {"joint1": (0.0, 0.0, 0.0), "joint2": (0.0, 0.0, L["h"]), "joint3": (L["a"], 0.0, 0.0),
                "tcp_joint": (L["c"], 0.0, 0.0)}

    ps = register(_four_joint_family("four-missing", origins=three_origins))
    with pytest.raises(ArmtwinError, match="no origin for joint4; expected origins for exactly joint1, joint2, "
                                           "joint3, joint4, tcp_joint"):
        ps.urdf()
    named3 = register(_four_joint_family("four-named3", joint_names=("joint1", "joint2", "joint3")))
    with pytest.raises(ArmtwinError, match="names 3 distinct joints .*expected joint_names with one name per joint"):
        named3.urdf()
