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
