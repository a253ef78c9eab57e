"""URDF arms for the tests: a 4-joint arm written here (every joint type, meshes in STL, OBJ and
DAE by relative and package:// paths, a fixed joint mid-chain, rotated origins), and the real arms
that ship with pybullet_data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pybullet_data
import trimesh

PYBULLET_DATA = Path(pybullet_data.getDataPath())
#: (file in pybullet_data, tip link or None for the default)
EXTERNAL = {
    "kuka": ("kuka_iiwa/model.urdf", None),
    "xarm": ("xarm/xarm6_robot.urdf", None),
    "panda": ("franka_panda/panda.urdf", "panda_hand"),
}

ARM4 = """<?xml version="1.0"?>
<!-- a four-joint test arm: revolute, revolute, prismatic, continuous -->
<robot name="arm4">
  <link name="base">
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><mesh filename="../meshes/base.stl"/></geometry>
    </collision>
  </link>
  <link name="link1">
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.03" length="0.1"/></geometry></collision>
  </link>
  <link name="link2">
    <visual><geometry><mesh filename="package://arm4_description/meshes/link2.obj"/></geometry></visual>
    <collision><geometry><mesh filename="package://arm4_description/meshes/link2.obj"/></geometry></collision>
  </link>
  <link name="link2b"/>
  <link name="link3">
    <collision>
      <origin xyz="0.02 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><mesh filename="package://arm4_description/meshes/link3.dae" scale="0.5 1 2"/></geometry>
    </collision>
  </link>
  <link name="link4">
    <collision><origin xyz="0.03 0 0"/><geometry><box size="0.06 0.03 0.03"/></geometry></collision>
  </link>
  <link name="tool">
    <collision><geometry><sphere radius="0.01"/></geometry></collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="5" velocity="1.5"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.02 0.01 0.15" rpy="0.1 -0.2 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="5" velocity="1.5"/>
  </joint>
  <joint name="elbow_fixed" type="fixed">
    <parent link="link2"/>
    <child link="link2b"/>
    <origin xyz="0.2 0 0" rpy="0 0.05 0"/>
  </joint>
  <joint name="joint3" type="prismatic">
    <parent link="link2b"/>
    <child link="link3"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.1" effort="20" velocity="0.2"/>
  </joint>
  <joint name="joint4" type="continuous">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.1 0 0.02" rpy="0 0 0"/>
    <axis xyz="1 0 1"/>
    <limit effort="2" velocity="3"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link4"/>
    <child link="tool"/>
    <origin xyz="0.06 0.01 0"/>
  </joint>
FINGER
</robot>
"""

FINGER = """  <link name="finger">
    <collision><origin xyz="0 0 0.01"/><geometry><box size="0.01 0.01 0.02"/></geometry></collision>
  </link>
  <joint name="finger_joint" type="prismatic">
    <parent link="tool"/>
    <child link="finger"/>
    <origin xyz="0 0 0.01"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.005" upper="0.03" effort="5" velocity="0.1"/>
  </joint>"""


def write_meshes(folder: Path) -> None:
    """STL, OBJ and DAE boxes under ``folder/arm4_description/meshes``."""
    meshes = folder / "arm4_description" / "meshes"
    meshes.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box((0.12, 0.12, 0.1)).export(meshes / "base.stl")
    link2 = trimesh.creation.box((0.2, 0.04, 0.04))
    link2.apply_translation((0.1, 0.0, 0.0))
    link2.export(meshes / "link2.obj")
    trimesh.creation.box((0.04, 0.03, 0.02)).export(meshes / "link3.dae")


def arm4_urdf(folder: Path, *, finger: bool = False, text: str | None = None) -> Path:
    """Write the 4-joint arm (``finger``: with a prismatic finger off the chain; ``text``: a
    variant of the document) and its meshes under ``folder``; returns the URDF's path."""
    write_meshes(folder)
    urdf = folder / "arm4_description" / "urdf" / "arm4.urdf"
    urdf.parent.mkdir(parents=True, exist_ok=True)
    doc = ARM4 if text is None else text
    urdf.write_text(doc.replace("FINGER\n", FINGER + "\n" if finger else ""))
    return urdf


def external_urdf(name: str) -> Path:
    return PYBULLET_DATA / EXTERNAL[name][0]


def linked_copy(name: str, folder: Path) -> Path:
    """A copy of a pybullet_data URDF in ``folder`` whose mesh folders are symlinks to the originals
    (so a rewrite can be written next to it)."""
    src = external_urdf(name)
    dst = folder / src.name
    dst.write_bytes(src.read_bytes())
    for entry in src.parent.iterdir():
        if entry.is_dir():
            os.symlink(entry, folder / entry.name)
    return dst


def random_q(model, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(model.lower, model.upper, size=(n, model.nq))
